"""Unit tests of deploy.base.config: strict typed TOML configuration."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest

from deploy.base.config import (
    LINK_NAMES,
    ConfigError,
    DeployConfig,
    LinkSection,
    dump_config,
    load_config,
    parse_config,
    parse_override,
)
from deploy.base.linkmodel import LinkModelConfig

REAL_1 = '[[vehicles.real]]\nagent = 1\nuri = "udpout:10.0.0.1:14550"\n'
RADIOS_OK = (
    '[[radios]]\nname = "r0"\nagents = [1, 2]\n[[radios]]\nname = "r1"\nagents = [3, 4, 5]\n'
)

# (TOML text, key named in the message and in ConfigError.key, fragments the message must hold)
BAD: list[tuple[str, str, tuple[str, ...]]] = [
    # ---- unknown keys, at every level
    ("bogus = 1", "bogus", ("bogus = 1: expected a key known in the top level", "fleet")),
    (
        "[fleet]\nkapa = 0.3",
        "fleet.kapa",
        ("fleet.kapa = 0.3: expected a key known in fleet", "kappa"),
    ),
    ("[fleet.rule_a]\nlambda = 1.0", "fleet.rule_a.lambda", ("= 1.0: expected", "lambda_sigma")),
    ("[target]\nw = 1.0", "target.w", ("target.w = 1.0: expected a key known in target",)),
    ("[initial]\nradius = 1.0", "initial.radius", ("radius_min",)),
    ("[vehicles]\ntau = 0.1", "vehicles.tau", ("tau_v_s",)),
    (REAL_1 + "port = 3", "vehicles.real[0].port", ("vehicles.real[0].port = 3", "agent, uri")),
    (
        '[[radios]]\nname = "r"\nagents = [1, 2, 3, 4, 5]\nrate = 3',
        "radios[0].rate",
        ("radios[0].rate = 3", "setpoint_rate_hz"),
    ),
    ('[zenoh]\nmode = "peer"', "zenoh.mode", ('zenoh.mode = "peer"', "router")),
    ("[zenoh.tls]\ncert = 1", "zenoh.tls.cert", ("zenoh.tls.cert = 1", "enabled")),
    ("[zenoh.auth]\nuser = 1", "zenoh.auth.user", ("zenoh.auth.user = 1", "enabled")),
    ("[rates]\nagent_hz = 1.0", "rates.agent_hz", ("world_hz",)),
    ("[sensors]\nnoise = 1.0", "sensors.noise", ("bearing_noise_std_rad",)),
    ("[cloud]\nurl = 1", "cloud.url", ("retry_policy",)),
    ("[links.wifi]\nloss_p = 0.1", "links.wifi", ("links.wifi = { loss_p = 0.1 }", "mavlink")),
    ("[links.cloud]\nloss = 0.1", "links.cloud.loss", ("loss_p", "partitions")),
    ("[run]\nseed = 1", "run.seed", ("duration_s",)),
    # ---- gains, sizes and distances
    ("[fleet]\nkappa = -1.0", "fleet.kappa", ("fleet.kappa = -1.0: expected a number > 0",)),
    ("[fleet]\nkappa = 0", "fleet.kappa", ("fleet.kappa = 0: expected a number > 0",)),
    ("[fleet]\nalpha = 0.0", "fleet.alpha", ("fleet.alpha = 0.0: expected a number > 0",)),
    ("[fleet]\nalpha = -0.4", "fleet.alpha", ("expected a number > 0",)),
    ("[fleet]\nn = 1", "fleet.n", ("fleet.n = 1: expected an integer >= 2",)),
    ("[fleet]\nn = 0", "fleet.n", ("fleet.n = 0: expected an integer >= 2",)),
    ("[fleet]\nd_star = 0.0", "fleet.d_star", ("fleet.d_star = 0.0: expected a number > 0",)),
    ("[fleet]\nd_star = -1.0", "fleet.d_star", ("expected a number > 0",)),
    ("[fleet]\nmin_dwell_s = 0.0", "fleet.min_dwell_s", ("expected a number > 0",)),
    ("[fleet.rule_a]\nsigma0 = 0.0", "fleet.rule_a.sigma0", ("expected a number > 0",)),
    ("[cloud]\nrequest_copies = 0", "cloud.request_copies", ("expected an integer >= 1",)),
    ("[cloud]\nrequest_copies = 1.5", "cloud.request_copies", ("expected an integer",)),
    ("[cloud]\nloss_memory_s = 0", "cloud.loss_memory_s", ("expected a number > 0",)),
    ("[fleet.rule_a]\neta0 = -2.0", "fleet.rule_a.eta0", ("expected a number > 0",)),
    # ---- wrong types
    ('[fleet]\nn = "5"', "fleet.n", ('fleet.n = "5": expected an integer',)),
    ("[fleet]\nn = 5.0", "fleet.n", ("fleet.n = 5.0: expected an integer",)),
    ("[fleet]\nn = true", "fleet.n", ("fleet.n = true: expected an integer",)),
    ('[fleet]\nkappa = "0.2"', "fleet.kappa", ('fleet.kappa = "0.2": expected a number',)),
    ("[fleet]\nkappa = inf", "fleet.kappa", ("fleet.kappa = inf: expected a finite number",)),
    ("[fleet]\nkappa = nan", "fleet.kappa", ("fleet.kappa = nan: expected a finite number",)),
    ("[fleet]\nname = 3", "fleet.name", ("fleet.name = 3: expected a string",)),
    ("fleet = 3", "fleet", ("fleet = 3: expected a table",)),
    ('[target]\nx = "0"', "target.x", ('target.x = "0": expected a number',)),
    ('[zenoh.tls]\nenabled = "yes"', "zenoh.tls.enabled", ("expected a boolean",)),
    (
        "[cloud]\nretry_backoff_s = 0.1",
        "cloud.retry_backoff_s",
        ("cloud.retry_backoff_s = 0.1: expected an array of numbers",),
    ),
    (
        '[cloud]\nretry_backoff_s = [0.1, "x"]',
        "cloud.retry_backoff_s[1]",
        ('cloud.retry_backoff_s[1] = "x": expected a number',),
    ),
    ('[radios]\nname = "r"', "radios", ("expected an array of tables",)),
    (
        '[fleet.rule_c]\nsigma = "high"',
        "fleet.rule_c.sigma",
        ('fleet.rule_c.sigma = "high": expected a number',),
    ),
    (
        "[initial]\npositions = [[1.0, 2.0, 3.0]]",
        "initial.positions[0]",
        ("initial.positions[0] = [1.0, 2.0, 3.0]: expected an array of 2 numbers",),
    ),
    # ---- enumerations and patterns
    ('[fleet]\nrule = "D"', "fleet.rule", ('fleet.rule = "D": expected one of "A", "B", "C"',)),
    ('[fleet]\nname = "a/b"', "fleet.name", ("expected a string of letters, digits",)),
    ('[fleet]\nname = ""', "fleet.name", ('fleet.name = "": expected a string of letters',)),
    (
        '[fleet.rule_a]\nreading = "loose"',
        "fleet.rule_a.reading",
        ('expected one of "bound", "literal"',),
    ),
    ('[vehicles]\nmodel = "bicycle"', "vehicles.model", ('"single_integrator", "second_order"',)),
    ('[vehicles]\npose_source = "gps"', "vehicles.pose_source", ('"mocap", "telemetry"',)),
    ('[zenoh]\nrouter = "127.0.0.1:7447"', "zenoh.router", ('like "tcp/HOST:PORT"',)),
    ('[cloud]\nretry_policy = "never"', "cloud.retry_policy", ('one of "retry", "skip"',)),
    ('[links.mocap]\njitter = "pareto"', "links.mocap.jitter", ('"uniform", "normal"',)),
    (
        '[[vehicles.real]]\nagent = 1\nuri = "tcp:1.2.3.4:5"',
        "vehicles.real[0].uri",
        ('like "udpout:HOST:PORT"',),
    ),
    # ---- ranges
    ("[initial]\nradius_min = 0.0", "initial.radius_min", ("expected a number > 0",)),
    (
        "[initial]\nradius_min = 3.0\nradius_max = 2.0",
        "initial.radius_max",
        ("initial.radius_max = 2.0: expected a number >= initial.radius_min (3.0)",),
    ),
    (
        "[vehicles]\nbase_port = 80",
        "vehicles.base_port",
        ("vehicles.base_port = 80: expected an integer in [1024, 65535]",),
    ),
    ("[vehicles]\ntau_v_s = 0.0", "vehicles.tau_v_s", ("expected a number > 0",)),
    ("[vehicles]\nv_max = -2.0", "vehicles.v_max", ("expected a number > 0",)),
    (
        "[rates]\nworld_hz = 100",
        "rates.world_hz",
        ("rates.world_hz = 100: expected a number >= 200",),
    ),
    ("[rates]\nmocap_hz = 0", "rates.mocap_hz", ("expected a number > 0",)),
    (
        "[rates]\nagent_pose_hz = 30",
        "rates.agent_pose_hz",
        ("rates.agent_pose_hz = 30", "mocap_hz = 100 divided by a whole number"),
    ),
    (
        "[rates]\nagent_pose_hz = 50",
        "rates.control_hz",
        ("rates.control_hz = 50", "a rate below the agents' poses (50/s)"),
    ),
    ("[rates]\nmocap_hz = 40", "rates.control_hz", ("below the agents' poses (40/s)",)),
    ("[sensors]\nmocap_dropout_p = 1.5", "sensors.mocap_dropout_p", ("a number in [0, 1]",)),
    (
        "[sensors]\nbearing_noise_std_rad = -0.1",
        "sensors.bearing_noise_std_rad",
        ("expected a number >= 0",),
    ),
    ("[cloud]\nrequest_timeout_s = 0.0", "cloud.request_timeout_s", ("expected a number > 0",)),
    (
        "[cloud]\nretry_backoff_s = [0.1, 0.0]",
        "cloud.retry_backoff_s[1]",
        ("cloud.retry_backoff_s[1] = 0.0: expected a number > 0",),
    ),
    ("[cloud]\nretry_backoff_s = []", "cloud.retry_backoff_s", ("a non-empty array",)),
    (
        "[links.cloud]\nloss_p = 1.5",
        "links.cloud.loss_p",
        ("links.cloud.loss_p = 1.5: expected a number in [0, 1]",),
    ),
    ("[links.command]\ndelay_s = -0.01", "links.command.delay_s", ("expected a number >= 0",)),
    ("[links.mavlink]\nseed = 1.5", "links.mavlink.seed", ("expected an integer",)),
    (
        "[links.bearing]\npartitions = [[2.0, 1.0]]",
        "links.bearing.partitions[0]",
        ("links.bearing.partitions[0] = [2.0, 1.0]: expected", "t2 > t1"),
    ),
    ("[links.bearing]\npartitions = [[1.0, 1.0]]", "links.bearing.partitions[0]", ("t2 > t1",)),
    ("[run]\nduration_s = 0", "run.duration_s", ("run.duration_s = 0: expected a number > 0",)),
    (
        '[[radios]]\nname = "r"\nagents = [1, 2, 3, 4, 5]\nsetpoint_rate_hz = 2.0',
        "radios[0].setpoint_rate_hz",
        ("= 2.0: expected a number > 2",),
    ),
    (
        '[[radios]]\nname = "r"\nagents = [1, 2, 3, 4, 5]\nmode = "attitude"',
        "radios[0].mode",
        ('"velocity", "position"',),
    ),
    (
        '[[radios]]\nname = "r"',
        "radios[0].agents",
        ("radios[0].agents is missing: expected an array of integers",),
    ),
    # ---- cross-field checks
    (
        "[initial]\npositions = [[2.0, 0.0], [0.0, 2.0]]",
        "initial.positions",
        ("initial.positions = [[2.0, 0.0], [0.0, 2.0]]: expected an array of fleet.n = 5",),
    ),
    (
        '[[radios]]\nname = "r0"\nagents = [1, 2]\n[[radios]]\nname = "r1"\nagents = [3, 4]',
        "radios",
        ("radios = [[1, 2], [3, 4]]: expected agent lists that partition 1..5", "[5]"),
    ),
    (
        '[[radios]]\nname = "r0"\nagents = [1, 2, 3]\n[[radios]]\nname = "r1"\nagents = [3, 4, 5]',
        "radios[1].agents",
        (
            "radios[1].agents = [3, 4, 5]: expected agents not already served "
            "by radios[0] (agent 3)",
        ),
    ),
    (
        '[[radios]]\nname = "r0"\nagents = [1, 2, 3, 4, 5, 6]',
        "radios[0].agents",
        ("agent ids in 1..fleet.n = 5 (got 6)",),
    ),
    ('[[radios]]\nname = "r0"\nagents = [0, 1, 2, 3, 4, 5]', "radios[0].agents", ("(got 0)",)),
    (
        '[[radios]]\nname = "r"\nagents = [1, 2]\n[[radios]]\nname = "r"\nagents = [3, 4, 5]',
        "radios[1].name",
        ('radios[1].name = "r": expected a name not already used by radios[0]',),
    ),
    ("[fleet]\nn = 6\n" + RADIOS_OK, "radios", ("partition 1..6", "[6]")),
    (
        '[[vehicles.real]]\nagent = 6\nuri = "udpout:10.0.0.1:14550"',
        "vehicles.real[0].agent",
        ("vehicles.real[0].agent = 6: expected an agent id in 1..fleet.n = 5",),
    ),
    (
        '[[vehicles.real]]\nagent = 0\nuri = "udpout:10.0.0.1:14550"',
        "vehicles.real[0].agent",
        ("vehicles.real[0].agent = 0: expected an integer >= 1",),
    ),
    (
        REAL_1 + '[[vehicles.real]]\nagent = 1\nuri = "udpout:10.0.0.2:14550"',
        "vehicles.real[1].agent",
        ("an agent not already given by vehicles.real[0]",),
    ),
    ("[fleet]\nmin_separation = 1.0", "fleet.min_separation", ("= 1.0: expected a number < 1",)),
    ("[fleet]\nmin_separation = -0.1", "fleet.min_separation", ("expected a number >= 0",)),
    # ---- duplicate ports
    (
        "[vehicles]\nbase_port = 7445",
        "vehicles.base_port",
        (
            "vehicles.base_port = 7445: expected a port not already used by zenoh.router port 7447",
            "vehicle 3",
        ),
    ),
    (
        '[zenoh]\nrouter = "tcp/127.0.0.1:14542"',
        "vehicles.base_port",
        ("= 14540: expected a port not already used by zenoh.router port 14542",),
    ),
    (
        '[[vehicles.real]]\nagent = 1\nuri = "udpin:0.0.0.0:14542"',
        "vehicles.base_port",
        ("already used by vehicles.real[0] port 14542", "vehicle 3 port 14542"),
    ),
    (
        REAL_1 + '[[vehicles.real]]\nagent = 2\nuri = "udpout:10.0.0.1:14550"',
        "vehicles.real[1].uri",
        ('"udpout:10.0.0.1:14550": expected a port not already used by vehicles.real[0]',),
    ),
    (
        '[[vehicles.real]]\nagent = 1\nuri = "udpin:0.0.0.0:7447"',
        "vehicles.real[0].uri",
        ("already used by zenoh.router port 7447",),
    ),
    (
        '[cloud]\nlisten = "tcp/127.0.0.1:7447"',
        "cloud.listen",
        ('"tcp/127.0.0.1:7447": expected a port not already used by zenoh.router port 7447',),
    ),
    (
        "[vehicles]\nbase_port = 7448",
        "vehicles.base_port",
        ("= 7448: expected a port not already used by cloud.listen port 7448",),
    ),
    (
        '[cloud]\nlisten = "udp/127.0.0.1:7448"',
        "cloud.listen",
        ('expected a string like "tcp/HOST:PORT", or "" for none',),
    ),
    (
        "[vehicles]\nbase_port = 65534",
        "vehicles.base_port",
        ("vehicles.base_port = 65534: expected an integer <= 65531",),
    ),
]


@pytest.mark.parametrize(("text", "key", "fragments"), BAD, ids=[c[1] for c in BAD])
def test_bad_config_names_key_value_and_expectation(
    text: str, key: str, fragments: tuple[str, ...]
) -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(text)
    message = str(info.value)
    assert info.value.key == key, message
    assert message.startswith(f"{key} "), message
    for fragment in fragments:
        assert fragment in message, message


# --------------------------------------------------------------------------- good configs


def test_default_loads_and_matches_dataclass_defaults() -> None:
    cfg = load_config()
    assert cfg == DeployConfig()
    assert (cfg.fleet.n, cfg.fleet.kappa, cfg.fleet.alpha, cfg.fleet.rule) == (5, 0.2, 0.4, "B")
    assert cfg.fleet.rule_a.lambda_sigma == 0.68 and cfg.fleet.rule_a.reading == "bound"
    assert cfg.key_prefix == "circumnav/demo"
    assert [(r.name, r.agents) for r in cfg.radios] == [("radio0", (1, 2, 3, 4, 5))]
    assert cfg.vehicles.port(1) == 14540 and cfg.vehicles.port(5) == 14544
    assert cfg.zenoh.router_endpoint == ("127.0.0.1", 7447)
    assert cfg.cloud.retry_backoff_s == (0.05, 0.1, 0.2, 0.4, 0.8)
    assert cfg.initial.positions is None
    assert all(getattr(cfg.links, name).model().is_perfect for name in LINK_NAMES)


def test_empty_file_is_the_default() -> None:
    assert parse_config("") == load_config()


def test_load_from_path(tmp_path: Path) -> None:
    path = tmp_path / "fleet.toml"
    path.write_text('[fleet]\nname = "lab-2"\nn = 4\nrule = "A"\n', encoding="utf-8")
    cfg = load_config(path)
    assert (cfg.fleet.name, cfg.fleet.n, cfg.fleet.rule) == ("lab-2", 4, "A")
    assert cfg.radios[0].agents == (1, 2, 3, 4)


def test_toml_syntax_error_names_the_source(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text("[fleet\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"broken\.toml: not valid TOML"):
        load_config(path)


def test_valid_cross_field_setups() -> None:
    cfg = parse_config(
        "[fleet]\nn = 5\n"
        + RADIOS_OK
        + REAL_1
        + '[[vehicles.real]]\nagent = 2\nuri = "udpout:10.0.0.2:14550"\n'
        "[initial]\npositions = [[2, 0], [0, 2], [-2, 0], [0, -2], [1.5, 1.5]]\n"
    )
    assert [r.agents for r in cfg.radios] == [(1, 2), (3, 4, 5)]
    assert cfg.vehicles.real[1].endpoint == ("udpout", "10.0.0.2", 14550)
    assert cfg.initial.positions is not None and cfg.initial.positions[4] == (1.5, 1.5)
    # The emulated port of a real vehicle's agent is free for others, e.g. the router.
    parse_config(REAL_1 + '[zenoh]\nrouter = "tcp/127.0.0.1:14540"\n')


# --------------------------------------------------------------------------- overrides


def test_overrides_use_toml_value_syntax() -> None:
    cfg = load_config(
        None,
        {
            "fleet.kappa": "0.3",
            "fleet.n": "7",
            "fleet.rule": '"A"',
            "fleet.name": "bare-name",
            "links.cloud.loss_p": "0.1",
            "links.cloud.partitions": "[[1.0, 2.5]]",
            "cloud.retry_backoff_s": "[0.1, 0.2]",
            "zenoh.tls.enabled": "true",
            "fleet.rule_c.sigma": "2",
        },
    )
    assert cfg.fleet.kappa == 0.3 and cfg.fleet.n == 7 and cfg.fleet.rule == "A"
    assert cfg.fleet.name == "bare-name"  # not a TOML value: taken as a bare string
    assert cfg.links.cloud.loss_p == 0.1 and cfg.links.cloud.partitions == ((1.0, 2.5),)
    assert cfg.links.mocap.loss_p == 0.0
    assert cfg.cloud.retry_backoff_s == (0.1, 0.2) and cfg.zenoh.tls.enabled is True
    assert dict(cfg.fleet.rule_c) == {"sigma": 2.0}
    assert cfg.radios[0].agents == tuple(range(1, 8))  # the default radio follows fleet.n


def test_override_into_array_of_tables(tmp_path: Path) -> None:
    path = tmp_path / "f.toml"
    path.write_text(RADIOS_OK, encoding="utf-8")
    cfg = load_config(path, {"radios[1].setpoint_rate_hz": "50", "radios[0].mode": '"position"'})
    assert cfg.radios[1].setpoint_rate_hz == 50.0 and cfg.radios[0].mode == "position"
    with pytest.raises(ConfigError, match=r"radios\[2\]"):
        load_config(path, {"radios[2].mode": '"position"'})


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"fleet.kappa": "-1"}, "fleet.kappa = -1: expected a number > 0"),
        ({"fleet.n": "1"}, "fleet.n = 1: expected an integer >= 2"),
        ({"fleet.kapa": "0.3"}, "fleet.kapa = 0.3: expected a key known in fleet"),
        ({"fleet.n.x": "1"}, "fleet.n = 5: expected a table"),
        ({"fleet..n": "1"}, "expected a dotted key"),
    ],
)
def test_bad_overrides_are_named(overrides: dict[str, str], fragment: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, overrides)
    assert fragment in str(info.value)


def test_parse_override() -> None:
    assert parse_override("fleet.kappa=0.3") == ("fleet.kappa", "0.3")
    assert parse_override(' fleet.name = "a=b" ') == ("fleet.name", '"a=b"')
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_override("fleet.kappa")


# --------------------------------------------------------------------------- dump


RICH = (
    '[fleet]\nname = "lab_1"\nn = 5\nkappa = 0.3\nrule = "C"\n'
    "[fleet.rule_c]\nsigma = 1.5\nmax_interval = 2\n"
    "[initial]\nseed = 9\npositions = [[2.0, 0.0], [0.0, 2.0], [-2.0, 0.0], [0.0, -2.0], "
    "[1e-7, -1.5e300]]\n"
    '[cloud]\ndb = "dir with \\"quotes\\" \\\\ and\\ttab é.sqlite"\nretry_policy = "skip"\n'
    "retry_backoff_s = []\n"
    '[links.cloud]\nseed = 4\njitter = "normal"\njitter_scale_s = 0.003\n'
    "partitions = [[10.0, 12.0], [30.0, 30.5]]\n" + RADIOS_OK + REAL_1
)


@pytest.mark.parametrize("text", ["", RICH], ids=["default", "rich"])
def test_dump_round_trips(text: str, tmp_path: Path) -> None:
    cfg = parse_config(text)
    dumped = dump_config(cfg)
    tomllib.loads(dumped)  # valid TOML
    path = tmp_path / "config.toml"
    path.write_text(dumped, encoding="utf-8")
    again = load_config(path)
    assert again == cfg
    assert dump_config(again) == dumped


def test_dump_writes_every_section_and_the_resolved_radios() -> None:
    raw = tomllib.loads(dump_config(load_config()))
    assert set(raw) == {f.name for f in dataclasses.fields(DeployConfig)}
    assert raw["radios"] == [
        {"name": "radio0", "agents": [1, 2, 3, 4, 5], "setpoint_rate_hz": 20.0, "mode": "auto"}
    ]
    assert "positions" not in raw["initial"]  # optional and unset: omitted


# --------------------------------------------------------------------------- links


def test_link_section_mirrors_link_model_config() -> None:
    section_fields = [f.name for f in dataclasses.fields(LinkSection)]
    model_fields = [f.name for f in dataclasses.fields(LinkModelConfig)]
    assert section_fields == ["seed", *model_fields]
    assert LinkSection().model() == LinkModelConfig()
    cfg = parse_config("[links.mavlink]\nloss_p = 0.2\nreorder_p = 0.1\nreorder_delay_s = 0.02\n")
    model = cfg.links.mavlink.model()
    assert (model.loss_p, model.reorder_p, model.reorder_delay_s) == (0.2, 0.1, 0.02)


def test_link_rngs_differ_per_link_and_instance() -> None:
    links = load_config().links
    draws = {
        (name, agent): links.rng(name, agent).random() for name in LINK_NAMES for agent in (1, 2)
    }
    assert len(set(draws.values())) == len(draws)
    assert links.rng("cloud", 1).random() == draws[("cloud", 1)]


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"fleet.rule_c.sigmaa": "1"}, "fleet.rule_c.sigmaa = 1.0: expected one of the keys sigma"),
        ({"fleet.rule_c.sigma": "-1"}, "fleet.rule_c.sigma = -1.0: expected a finite number > 0"),
    ],
)
def test_rule_c_table_is_checked_against_the_core(override, message):
    with pytest.raises(ConfigError) as err:
        load_config(None, override)
    assert message in str(err.value)


@pytest.mark.parametrize(
    ("value", "n", "on"),
    [("auto", 5, False), ("auto", 6, True), ("on", 5, True), ("off", 6, False)],
)
def test_fresh_bearing_auto_is_on_for_an_even_fleet(value, n, on):
    # an even ring that winds up puts two vehicles on one point (docs/REPRODUCTION.md)
    from deploy.base.session import control_params

    cfg = load_config(None, {"fleet.fresh_bearing": value, "fleet.n": str(n)})
    assert cfg.fleet.fresh_bearing_on is on and control_params(cfg).fresh_bearing is on


@pytest.mark.parametrize("n", [5, 6])
def test_fresh_bearing_is_on_by_default_for_every_fleet(n):
    # a wound ring of odd N is a star polygon, not the mission's
    from deploy.base.session import control_params

    cfg = load_config(None, {"fleet.n": str(n)})
    assert cfg.fleet.fresh_bearing == "on" and control_params(cfg).fresh_bearing


def test_fresh_bearing_takes_a_word_not_a_boolean():
    with pytest.raises(ConfigError, match=r'fleet\.fresh_bearing = true: expected one of "auto"'):
        load_config(None, {"fleet.fresh_bearing": "true"})


def test_the_direct_cloud_link_is_secured_like_the_router() -> None:
    """With zenoh.tls on, agents reach the cloud's direct link over TLS too; with auth alone
    it stays on tcp/ (and checks their passwords, deploy.base.security)."""
    assert load_config(None, {}).cloud_direct == "tcp/127.0.0.1:7448"
    assert load_config(None, {"cloud.listen": '""'}).cloud_direct == ""
    assert load_config(None, {"zenoh.auth.enabled": "true"}).cloud_direct == "tcp/127.0.0.1:7448"
    tls = load_config(None, {"zenoh.tls.enabled": "true"})
    assert tls.cloud_direct == "tls/127.0.0.1:7448"
    assert load_config(None, {"zenoh.tls.enabled": "true", "cloud.listen": '""'}).cloud_direct == ""


def test_agents_may_take_every_kth_mocap_frame() -> None:
    """rates.agent_pose_hz: the router throttles each agent's pose key, halfway between k and
    k - 1 frame periods, and the agents' command hold is their pose period."""
    from deploy.launch.router import pose_throttles

    every = load_config(None, {"fleet.n": "3"})
    assert (every.rates.pose_every, every.rates.agent_pose_period) == (1, 0.01)
    assert pose_throttles(every) == []
    half = load_config(
        None, {"fleet.n": "3", "rates.agent_pose_hz": "50", "rates.control_hz": "25"}
    )
    assert half.rates.pose_every == 2
    assert half.rates.agent_pose_period == pytest.approx(0.02)
    keys = [f"circumnav/{half.fleet.name}/mocap/pose/{i}" for i in (1, 2, 3)]
    assert pose_throttles(half) == [(k, pytest.approx(100 / 1.5)) for k in keys]


def test_sim_section_defaults_and_errors_name_the_key() -> None:
    """[sim]: what `circumnav sim run` simulates; same loader, unknown keys and bad values
    are errors naming the key; the horizon defaults to the mission's duration."""
    cfg = load_config(None, {})
    assert (cfg.sim.mode, cfg.sim.horizon_s, cfg.sim.t0) == ("planar", None, "snapshot")
    assert (cfg.sim.first_accesses, cfg.sim.t0_omega) == ("in_turn", "alpha")
    with pytest.raises(ConfigError, match=r"sim\.horizon = 3: expected a key known in sim"):
        load_config(None, {"sim.horizon": "3"})
    with pytest.raises(ConfigError, match=r"sim\.download_age_s = -0.1: expected a number >= 0"):
        load_config(None, {"sim.download_age_s": "-0.1"})
    with pytest.raises(ConfigError, match=r'sim\.first_accesses = "all": expected one of'):
        load_config(None, {"sim.first_accesses": "all"})
    set_ = load_config(None, {"sim.horizon_s": "40", "sim.mode": "circle"})
    assert parse_config(dump_config(set_)) == set_


def test_sim_run_takes_the_fleets_gains_rule_and_starts() -> None:
    """One set of defaults: the scenario of `sim run` with no arguments is the default fleet
    `circumnav up` flies, its parameters built by the same control_params."""
    import argparse

    from deploy.base.config import initial_positions
    from deploy.base.session import control_params
    from world.sim.run import add_run_arguments, build, load

    ap = argparse.ArgumentParser()
    add_run_arguments(ap)
    cfg = load_config(None, {})
    scn = build(load(ap.parse_args([])))
    assert scn.params == control_params(cfg)
    assert (scn.params.kappa, scn.params.alpha, scn.params.rule) == (0.2, 0.4, "B")
    assert scn.initial == initial_positions(cfg) and scn.horizon == cfg.run.duration_s
    flags = build(
        load(
            ap.parse_args(
                ["--kappa", "1", "--set", "fleet.alpha=0.5", "--t0", "sequential", "--horizon", "9"]
            )
        )
    )
    assert (flags.params.kappa, flags.params.alpha, flags.t0, flags.horizon) == (
        1.0,
        0.5,
        "sequential",
        9.0,
    )


def test_express_is_refused_with_one_zenoh_thread_and_named() -> None:
    with pytest.raises(ConfigError, match=r"zenoh\.qos\.express = true: expected false with"):
        load_config(None, {"zenoh.qos.express": "true"})
    cfg = load_config(None, {"zenoh.qos.express": "true", "zenoh.runtime": '"pools"'})
    assert cfg.zenoh.qos.express and cfg.zenoh.runtime == "pools"


def test_the_hot_publishers_default_to_zenohs_priority_and_poses_drop() -> None:
    import zenoh

    from deploy.base.qos import publisher_options

    qos = load_config(None).zenoh.qos
    pose, cmd = publisher_options("pose", qos), publisher_options("command", qos)
    assert pose["priority"] == zenoh.Priority.DEFAULT and not pose["express"]
    assert pose["congestion_control"] == zenoh.CongestionControl.DROP
    assert cmd["congestion_control"] == zenoh.CongestionControl.BLOCK
