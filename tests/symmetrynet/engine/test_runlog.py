"""symmetrynet.engine.runlog: the run's ``log.jsonl``, appended per epoch, trimmed on resume."""

from __future__ import annotations

import json
from pathlib import Path

from symmetrynet.engine.runlog import append_log, trim_log


def _records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]


def test_append_log_writes_one_json_line_per_record(tmp_path: Path):
    append_log(tmp_path, {"epoch": 0, "train": {"total": 1.5}})
    append_log(tmp_path, {"epoch": 1, "train": {"total": 0.5}})
    text = (tmp_path / "log.jsonl").read_text()
    assert text == '{"epoch": 0, "train": {"total": 1.5}}\n{"epoch": 1, "train": {"total": 0.5}}\n'


def test_trim_log_keeps_the_first_epochs(tmp_path: Path):
    for epoch in range(4):
        append_log(tmp_path, {"epoch": epoch})
    trim_log(tmp_path, 2)
    assert _records(tmp_path) == [{"epoch": 0}, {"epoch": 1}]
    assert [p.name for p in tmp_path.iterdir()] == ["log.jsonl"]  # no temporary file left


def test_trim_log_to_zero_epochs_empties_it(tmp_path: Path):
    append_log(tmp_path, {"epoch": 0})
    trim_log(tmp_path, 0)
    assert (tmp_path / "log.jsonl").read_text() == ""


def test_trim_log_leaves_a_log_within_the_epochs_untouched(tmp_path: Path):
    (tmp_path / "log.jsonl").write_text('{"epoch": 0}\n\n{"epoch": 1}\n')
    trim_log(tmp_path, 5)
    assert (tmp_path / "log.jsonl").read_text() == '{"epoch": 0}\n\n{"epoch": 1}\n'


def test_trimming_drops_blank_lines_and_records_without_an_epoch(tmp_path: Path):
    (tmp_path / "log.jsonl").write_text('{"epoch": 0}\n\n{"note": "x"}\n{"epoch": 3}\n')
    trim_log(tmp_path, 1)
    assert (tmp_path / "log.jsonl").read_text() == '{"epoch": 0}\n'


def test_trim_log_without_a_log_writes_none(tmp_path: Path):
    trim_log(tmp_path, 3)
    assert list(tmp_path.iterdir()) == []
