"""Schema migrations (Alembic): a database made by the release before migrations is stamped
and upgraded with its rows intact; a new database gets the models' schema from the
migrations; a database from a newer release is one clear start-up line."""

from __future__ import annotations

import json
import sqlite3
from datetime import UTC, datetime
from pathlib import Path, PurePosixPath

import pytest
import tomllib
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import create_engine, text
from sqlalchemy.orm import Session

from stc_service.api.startup import StartupError, check_database
from stc_service.store import SequenceStatus, SequenceStore
from stc_service.store.database import (
    BASELINE_REVISION,
    MIGRATIONS,
    alembic_config,
    current_revision,
    head_revision,
)
from stc_service.store.models import Base
from tests.previous_release_models import (
    PreviousBase,
    PreviousFrameErrorRow,
    PreviousSequenceRow,
)

ROOT = Path(__file__).resolve().parent.parent


def _previous_release_database(path: Path) -> str:
    """The database as the release before migrations left it: create_all, one sequence with
    a frame error, no alembic_version."""
    url = f"sqlite:///{path}"
    engine = create_engine(url)
    PreviousBase.metadata.create_all(engine)
    now = datetime(2026, 11, 2, 9, 30, tzinfo=UTC)
    with Session(engine) as session, session.begin():
        session.add(
            PreviousSequenceRow(
                id="20261102T093000-abc123",
                kind="capture",
                status="done",
                action="walk",
                fps=30.0,
                n_frames_planned=12,
                n_frames_captured=11,
                created_at=now,
                updated_at=now,
                message="11/12 frames",
                progress={"mesh": {"done": 11, "total": 11}},
                timings={"mesh": 2.5},
                missing_views={"4": ["cam07"]},
                sync_flags={"4": ["spread 2.1 ms"], "9": ["frame id out of step: cam02"]},
                skeleton_stages=["final"],
            )
        )
        session.add(
            PreviousFrameErrorRow(
                sequence_id="20261102T093000-abc123",
                frame_index=4,
                stage="hull",
                message="too few views",
            )
        )
    engine.dispose()
    return url


def _revision(url: str) -> str | None:
    engine = create_engine(url)
    with engine.connect() as connection:
        revision = current_revision(connection)
    engine.dispose()
    return revision


def test_a_previous_release_database_is_upgraded_with_its_rows(tmp_path: Path) -> None:
    url = _previous_release_database(tmp_path / "stc.sqlite3")
    assert _revision(url) is None
    store = SequenceStore.open(url, tmp_path / "data")
    try:
        record = store.get("20261102T093000-abc123")
        assert record.status is SequenceStatus.DONE and record.action == "walk"
        assert (record.frames_planned, record.frames_captured) == (12, 11)
        assert record.missing_views == {4: ["cam07"]} and record.skeleton_stages == ("final",)
        assert record.sync_flags == {4: ["spread 2.1 ms"], 9: ["frame id out of step: cam02"]}
        assert (record.frames_missing_views, record.frames_flagged) == (1, 2)
        assert [p.frame for p in store.problem_frame_sets(record.id)[0]] == [4, 9]
        assert [(e.frame, e.stage) for e in record.frame_errors] == [(4, "hull")]
        store.set_status(record.id, SequenceStatus.FAILED, "reprocessed")  # still writable
        assert store.get(record.id).message == "reprocessed"
    finally:
        store.close()
    assert _revision(url) == head_revision()
    # opening it again is a no-op
    SequenceStore.open(url, tmp_path / "data").close()
    assert _revision(url) == head_revision()


def test_the_frame_sets_migration_goes_down_and_up_again_with_its_rows(tmp_path: Path) -> None:
    url = _previous_release_database(tmp_path / "stc.sqlite3")
    SequenceStore.open(url, tmp_path / "data").close()
    engine = create_engine(url)
    with engine.begin() as connection:
        command.downgrade(alembic_config(connection), BASELINE_REVISION)
        kept = connection.execute(text("SELECT missing_views, sync_flags FROM sequences")).one()
    engine.dispose()
    assert json.loads(kept[0]) == {"4": ["cam07"]} and set(json.loads(kept[1])) == {"4", "9"}
    store = SequenceStore.open(url, tmp_path / "data")
    try:
        record = store.get("20261102T093000-abc123")
    finally:
        store.close()
    assert (record.frames_missing_views, record.frames_flagged) == (1, 2)
    assert record.missing_views == {4: ["cam07"]} and list(record.sync_flags) == [4, 9]


def test_a_new_database_gets_the_models_schema_from_the_migrations(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'new.sqlite3'}"
    SequenceStore.open(url, tmp_path / "data").close()
    engine = create_engine(url)
    with engine.connect() as connection:
        assert current_revision(connection) == head_revision()
        differences = compare_metadata(MigrationContext.configure(connection), Base.metadata)
    engine.dispose()
    assert differences == []
    # every revision descends from the baseline (the schema of the release before migrations)
    assert ScriptDirectory(str(MIGRATIONS)).get_bases() == [BASELINE_REVISION]


def test_a_newer_release_database_is_one_clear_start_up_line(tmp_path: Path) -> None:
    path = tmp_path / "stc.sqlite3"
    url = _previous_release_database(path)
    with sqlite3.connect(path) as connection:
        connection.execute("CREATE TABLE alembic_version (version_num VARCHAR(32) PRIMARY KEY)")
        connection.execute("INSERT INTO alembic_version VALUES ('9999_from_the_future')")
    with pytest.raises(StartupError) as raised:
        check_database(url)
    message = str(raised.value)
    assert len(message.splitlines()) == 1
    assert str(path) in message and "9999_from_the_future" in message and "newer" in message


def test_the_migrations_are_shipped_as_package_data() -> None:
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    globs = setuptools["package-data"]["stc_service.store"]
    package = ROOT / "stc_service" / "store"
    files = [p for p in MIGRATIONS.rglob("*") if p.is_file() and "__pycache__" not in p.parts]
    assert {p.name for p in files} >= {"env.py", "script.py.mako", "0001_baseline.py"}
    for path in files:
        relative = PurePosixPath(path.relative_to(package).as_posix())
        assert any(relative.match(pattern) for pattern in globs), relative
