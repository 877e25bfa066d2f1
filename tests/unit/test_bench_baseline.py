"""circumnav bench baseline: the arguments it refuses and the table it prints."""

from __future__ import annotations

from pathlib import Path

import pytest

from deploy.bench import baseline


def test_a_folder_that_is_no_checkout_is_refused(tmp_path: Path, capsys) -> None:
    assert baseline.main(tmp_path, [5], 1.0, 1, tmp_path / "out.json") == 2
    assert "expected a circumnav checkout" in capsys.readouterr().err
    assert not (tmp_path / "out.json").exists()


def test_the_table_gives_each_side_against_the_baseline(capsys) -> None:
    def m(p99: float) -> dict[str, float]:
        return {"p50_ms": p99 / 3, "p99_ms": p99, "cores": 0.5}

    result = {
        "sides": {"baseline": "/a", "now": "/b"},
        "sizes": {"5": {"median": {"baseline": m(10.0), "now": m(4.0)}}},
    }
    baseline.print_table(result)
    now = next(line for line in capsys.readouterr().out.splitlines() if " now " in line)
    assert now.split()[-1] == "0.40" and pytest.approx(float(now.split()[3])) == 4.0
