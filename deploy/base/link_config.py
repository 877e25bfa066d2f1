"""The per-link impairment sections of the deployment config (``[links.cloud]``, ...): what
:mod:`deploy.base.linkmodel` applies to each link, and the seed of its draws."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from deploy.base.linkmodel import LinkModelConfig, link_rng
from deploy.base.typed_config import PROBABILITY, Check, ge, setting

LINK_NAMES: tuple[str, ...] = ("cloud", "mocap", "bearing", "command", "mavlink")


@dataclass(frozen=True, slots=True)
class LinkSection:
    """A link's impairments (see :class:`deploy.base.linkmodel.LinkModelConfig`) and its seed."""

    seed: int = 0
    delay_s: float = setting(0.0, check=(ge(0),))
    jitter: Literal["none", "uniform", "normal", "exponential"] = "none"
    jitter_scale_s: float = setting(0.0, check=(ge(0),))
    loss_p: float = setting(0.0, check=(PROBABILITY,))
    p_good_to_bad: float = setting(0.0, check=(PROBABILITY,))
    p_bad_to_good: float = setting(1.0, check=(PROBABILITY,))
    loss_in_good: float = setting(0.0, check=(PROBABILITY,))
    loss_in_bad: float = setting(1.0, check=(PROBABILITY,))
    duplicate_p: float = setting(0.0, check=(PROBABILITY,))
    reorder_p: float = setting(0.0, check=(PROBABILITY,))
    reorder_delay_s: float = setting(0.0, check=(ge(0),))
    partitions: tuple[tuple[float, float], ...] = setting(
        (), each=(Check(lambda p: p[1] > p[0], " [t1, t2] with t2 > t1"),)
    )

    def model(self) -> LinkModelConfig:
        """The link model configuration (everything but ``seed``)."""
        return LinkModelConfig(
            **{f.name: getattr(self, f.name) for f in dataclasses.fields(LinkModelConfig)}
        )


@dataclass(frozen=True, slots=True)
class LinksSection:
    """Per-link impairments; one :class:`LinkSection` per name in ``LINK_NAMES``."""

    cloud: LinkSection = field(default_factory=LinkSection)
    mocap: LinkSection = field(default_factory=LinkSection)
    bearing: LinkSection = field(default_factory=LinkSection)
    command: LinkSection = field(default_factory=LinkSection)
    mavlink: LinkSection = field(default_factory=LinkSection)

    def rng(self, name: str, *stream: int) -> np.random.Generator:
        """Generator of one instance of link ``name`` (e.g. ``stream = (agent,)``), independent
        of every other link and instance."""
        section: LinkSection = getattr(self, name)
        return link_rng(section.seed, LINK_NAMES.index(name), *stream)
