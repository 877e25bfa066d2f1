"""The store's page size: a new file gets the small page that makes a commit cheap; a file
written with another page size keeps it and serves its rows as before."""

import sqlite3
from pathlib import Path

from agent.core.row import CloudRow
from cloud.store import PAGE_SIZE, RowStore


def _page_size(path: Path) -> int:
    conn = sqlite3.connect(str(path))
    try:
        return int(conn.execute("PRAGMA page_size").fetchone()[0])
    finally:
        conn.close()


def test_a_new_file_gets_the_small_page(tmp_path: Path) -> None:
    db = tmp_path / "cloud.db"
    with RowStore(db) as store:
        store.put_many([CloudRow(1, 1.0, (1.0, 0.0), 0.5, 1.25)])
    assert PAGE_SIZE == 1024 and _page_size(db) == PAGE_SIZE


def test_a_file_with_the_default_page_keeps_it_and_its_rows(tmp_path: Path) -> None:
    db = tmp_path / "old.db"
    conn = sqlite3.connect(str(db))  # as an earlier version left it: 4 KiB pages, WAL
    conn.execute("PRAGMA page_size=4096")
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute("CREATE TABLE other (x)")
    conn.close()
    rows = [CloudRow(a, 2.0 + a, (0.0, 1.0), 0.25 * a, 3.0 + a) for a in (1, 2, 3)]
    with RowStore(db) as store:
        store.put_many(rows)
    with RowStore(db) as store:
        assert sorted(store.load_all().values(), key=lambda r: r.agent) == rows
    assert _page_size(db) == 4096
