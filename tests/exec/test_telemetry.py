"""Telemetry logs (JSON Lines): what the writer writes, the reader reads back."""

import math

import pytest

from vine_plan.errors import InvalidInputError
from vine_plan.exec.telemetry import Telemetry, read_log

RECORDS = [
    {"type": "tick", "t": 0.01, "k": 0, "cmd": [1, 2, 3, 4, 5], "status": ["OPERATION ENABLED"] * 5},
    {"type": "event", "event": "segment_done", "segment": 0, "kind": "approach", "t_s": 1.5},
    {"type": "summary", "status": "succeeded", "reason": "", "final_tip_error_mm": None},
]


def test_records_are_read_back_in_order(tmp_path):
    """Every record written is read back equal and in order, one line each."""
    log = Telemetry(tmp_path / "r.jsonl")
    for r in RECORDS:
        log.write(r)
    log.close()
    assert read_log(tmp_path / "r.jsonl") == RECORDS
    assert len((tmp_path / "r.jsonl").read_text().splitlines()) == len(RECORDS)


def test_each_record_is_flushed_as_written(tmp_path):
    """A record is on disk as soon as write returns, before the log is closed (a killed run keeps it)."""
    log = Telemetry(tmp_path / "r.jsonl")
    try:
        for i, r in enumerate(RECORDS, start=1):
            log.write(r)
            assert read_log(tmp_path / "r.jsonl") == RECORDS[:i]
    finally:
        log.close()


def test_a_log_without_a_path_keeps_nothing(tmp_path):
    """With no path the log accepts records and writes no file."""
    log = Telemetry(None)
    log.write(RECORDS[0])
    log.close()
    log.close()  # closing twice is harmless
    assert list(tmp_path.iterdir()) == []


def test_a_torn_last_line_is_skipped(tmp_path):
    """A last line cut short (the writer was killed mid-line) is skipped; the complete lines are read."""
    p = tmp_path / "r.jsonl"
    log = Telemetry(p)
    for r in RECORDS[:2]:
        log.write(r)
    log.close()
    with open(p, "a", encoding="utf-8") as f:
        f.write('{"type": "tick", "t": 0.0')
    assert read_log(p) == RECORDS[:2]


def test_a_torn_line_before_the_last_is_an_error(tmp_path):
    """A broken line anywhere but at the end is damage, not a kill: one line naming the file and line."""
    p = tmp_path / "r.jsonl"
    p.write_text('{"type": "tick"}\n{"type": "ti\n{"type": "summary"}\n', encoding="utf-8")
    with pytest.raises(InvalidInputError, match=r"line 2 is not JSON") as e:
        read_log(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_a_line_that_is_not_an_object_is_an_error(tmp_path):
    """A line holding JSON that is not an object is refused with its line number."""
    p = tmp_path / "r.jsonl"
    p.write_text('{"type": "tick"}\n[1, 2]\n', encoding="utf-8")
    with pytest.raises(InvalidInputError, match=r"line 2 is not a JSON object"):
        read_log(p)


def test_a_log_that_is_not_utf8_is_an_error(tmp_path):
    """A log with bytes that are not UTF-8 is one InvalidInputError line, not a decode error."""
    p = tmp_path / "r.jsonl"
    p.write_bytes(b'{"type": "tick"}\n\xff\xfe\n')
    with pytest.raises(InvalidInputError, match="not UTF-8"):
        read_log(p)


def test_missing_or_unwritable_logs_are_errors(tmp_path):
    """Reading a missing log or writing into a missing directory is an InvalidInputError naming the path."""
    with pytest.raises(InvalidInputError, match="cannot read the log"):
        read_log(tmp_path / "absent.jsonl")
    with pytest.raises(InvalidInputError, match="cannot write the log"):
        Telemetry(tmp_path / "no" / "such" / "dir" / "r.jsonl")


def test_a_record_that_is_not_json_leaves_no_partial_line(tmp_path):
    """A record with NaN is refused (ValueError) before anything is written: the log stays readable."""
    p = tmp_path / "r.jsonl"
    log = Telemetry(p)
    log.write(RECORDS[0])
    with pytest.raises(ValueError):
        log.write({"type": "tick", "t": math.nan})
    log.write(RECORDS[1])
    log.close()
    assert read_log(p) == RECORDS[:2]


def test_run_time_is_read_from_a_log_being_written(tmp_path):
    """run_time_s follows a live run: the last complete tick counts, a half-written line does not."""
    from vine_plan.exec.telemetry import run_time_s

    log = tmp_path / "run.jsonl"
    assert run_time_s(log) == 0.0
    log.write_text('{"type":"event","event":"start"}\n{"type":"tick","t":0.01}\n{"type":"tick","t":0.02}\n{"type":"ti')
    assert run_time_s(log) == 0.02
