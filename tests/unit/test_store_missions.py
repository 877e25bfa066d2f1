"""The cloud's store across missions: a restart within a mission serves its rows, a new mission
starts with none and the old rows are archived, never deleted."""

import sqlite3
from pathlib import Path

import pytest

from agent.core.row import CloudRow
from cloud.store import RowStore

A, B = 1_797_600_000.25, 1_797_603_600.5  # two missions' t = 0 [wall-clock s]


def _row(agent: int, tau: float) -> CloudRow:
    return CloudRow(agent, tau, (1.0, 0.0), 0.5, tau + 0.25)


def test_a_restart_in_the_same_mission_keeps_its_rows(tmp_path: Path) -> None:
    db = tmp_path / "cloud.sqlite"
    with RowStore(db, mission=A) as store:
        store.put_many([_row(1, 40.0), _row(2, 39.5)])
    with RowStore(db, mission=float(repr(A))) as store:  # the epoch as it crosses argv
        assert store.archived == 0 and store.mission() == A
        assert store.load_all() == {1: _row(1, 40.0), 2: _row(2, 39.5)}


def test_a_new_mission_starts_empty_and_archives_the_old_rows(tmp_path: Path) -> None:
    db = tmp_path / "cloud.sqlite"
    with RowStore(db, mission=A) as store:
        store.put_many([_row(1, 40.0), _row(2, 39.5)])
    with RowStore(db, mission=B) as store:
        assert (store.archived, store.archived_mission, store.mission()) == (2, A, B)
        assert store.load_all() == {}
        store.put(_row(1, 0.5))  # τ from 0 again: accepted by the table, stored
        assert sorted(store.archive(), key=lambda x: x[1].agent) == [
            (A, _row(1, 40.0)),
            (A, _row(2, 39.5)),
        ]
    with RowStore(db, mission=B) as store:  # and B's own restart keeps B's row
        assert store.archived == 0 and store.load_all() == {1: _row(1, 0.5)}
        assert len(store.archive()) == 2


def test_a_file_without_a_recorded_mission_is_archived_as_unknown(tmp_path: Path) -> None:
    db = tmp_path / "cloud.sqlite"
    with RowStore(db) as store:  # no mission: the file records none
        store.put(_row(3, 12.0))
        assert store.mission() is None
    with RowStore(db) as store:  # and without one nothing is checked
        assert store.archived == 0 and store.load_all() == {3: _row(3, 12.0)}
    with RowStore(db, mission=B) as store:
        assert (store.archived, store.archived_mission) == (1, None)
        assert store.load_all() == {} and store.archive() == [(None, _row(3, 12.0))]


def test_an_empty_file_just_records_the_mission(tmp_path: Path) -> None:
    db = tmp_path / "cloud.sqlite"
    with RowStore(db, mission=A) as store:
        assert store.archived == 0 and store.mission() == A
    conn = sqlite3.connect(db)
    assert conn.execute("SELECT COUNT(*) FROM rows_archive").fetchone() == (0,)
    conn.close()


def test_the_archive_is_one_transaction(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    db = tmp_path / "cloud.sqlite"
    with RowStore(db, mission=A) as store:
        store.put(_row(1, 40.0))
    real = sqlite3.Connection.execute

    class Failing(sqlite3.Connection):
        def execute(self, sql: str, *args: object) -> sqlite3.Cursor:  # type: ignore[override]
            if sql.startswith("DELETE FROM rows"):
                raise sqlite3.OperationalError("disk I/O error")
            return real(self, sql, *args)

    monkeypatch.setattr(sqlite3, "connect", lambda *a, **k: Failing(*a, **k))
    with pytest.raises(sqlite3.OperationalError):
        RowStore(db, mission=B)
    monkeypatch.undo()
    with RowStore(db, mission=A) as store:  # rolled back: still mission A with its row
        assert store.archived == 0 and store.load_all() == {1: _row(1, 40.0)}
        assert store.archive() == []
