"""The disk cache (issue 15): same results with and without it, corrupt entries rebuilt,
atomic writes, and the ``cache`` commands."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from vine_plan import cache

ROOT = Path(__file__).resolve().parent.parent
OBJECT = str(ROOT / "problems/grasp/strawberry.toml")  # every solver is built for its candidates


def _cli(*args, cache_dir: Path | None, enabled: bool = True) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["VINE_PLAN_CACHE"] = "on" if enabled else "off"
    if cache_dir is not None:
        env["VINE_PLAN_CACHE_DIR"] = str(cache_dir)
    return subprocess.run(
        [sys.executable, "-m", "vine_plan.cli", *args], capture_output=True, text=True, env=env, timeout=600
    )


def _plan_without_timings(path: Path) -> dict:
    d = json.loads(path.read_text())
    for k in ("timings_ms", "solve_time_ms"):
        d["summary"].pop(k, None)
    for c in d["summary"]["candidates"]:
        c.pop("solve_time_ms", None)
    d.pop("created", None)
    return d


def _entries(cache_dir: Path) -> list[Path]:
    return sorted(p for p in cache_dir.rglob("*.bin"))


@pytest.fixture(scope="module")
def three_runs(tmp_path_factory):
    """The same grasp planned with the cache off, with an empty cache (filling it) and with the
    filled cache, each in a fresh process."""
    tmp = tmp_path_factory.mktemp("cache")
    plans = {}
    for name, enabled in (("off", False), ("empty", True), ("filled", True)):
        out = tmp / f"{name}.json"
        r = _cli("grasp", OBJECT, "-o", str(out), cache_dir=tmp / "c", enabled=enabled)
        assert r.returncode == 0, r.stderr
        plans[name] = out
        if name == "off":
            assert not (tmp / "c").exists(), "VINE_PLAN_CACHE=off wrote to the cache"
    return tmp, plans


def test_plans_are_identical_with_and_without_the_cache(three_runs):
    _, plans = three_runs
    off = _plan_without_timings(plans["off"])
    assert _plan_without_timings(plans["empty"]) == off
    assert _plan_without_timings(plans["filled"]) == off


def test_the_first_call_fills_the_cache_with_solvers_maps_and_curves(three_runs):
    tmp, _ = three_runs
    kinds = {p.name.split("-", 1)[0] for p in _entries(tmp / "c")}
    assert {"nlp", "maps", "curve", "seeds"} <= kinds


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage", "empty"])
def test_a_corrupt_entry_is_rebuilt_not_fatal(three_runs, tmp_path, damage):
    src, plans = three_runs
    import shutil

    c = tmp_path / "c"
    shutil.copytree(src / "c", c)
    for p in _entries(c):
        blob = bytearray(p.read_bytes())
        if damage == "truncate":
            blob = blob[: len(blob) // 2]
        elif damage == "flip":
            blob[len(blob) // 2] ^= 0x40
        elif damage == "garbage":
            blob = bytearray(b"not a cache entry" * 3)
        else:
            blob = bytearray()
        p.write_bytes(bytes(blob))
    out = tmp_path / "plan.json"
    r = _cli("grasp", OBJECT, "-o", str(out), cache_dir=c)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    assert _plan_without_timings(out) == _plan_without_timings(plans["off"])
    # every entry was written again, whole
    for p in _entries(c):
        assert cache._read(p) is not None, p


def test_an_unwritable_cache_is_skipped(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache folder would be")
    out = tmp_path / "plan.json"
    r = _cli("grasp", str(ROOT / "problems/grasp/plastic_screw.toml"), "-o", str(out), cache_dir=blocker / "c")
    assert r.returncode == 0, r.stderr
    assert out.exists()


def test_cache_info_and_clear(three_runs, tmp_path):
    import shutil

    src, _ = three_runs
    c = tmp_path / "c"
    shutil.copytree(src / "c", c)
    stale = c / "0.0.0-0000000000" / "shared" / "maps-0123.bin"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"old")
    r = _cli("cache", "info", "--json", cache_dir=c)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["path"] == str(c) and d["exit_code"] == 0
    files = {e["file"]: e for e in d["entries"]}
    assert len(files) == len(_entries(c))
    assert d["total_bytes"] == sum(p.stat().st_size for p in _entries(c))
    assert files[str(stale.relative_to(c))]["stale"] is True
    assert sum(not e["stale"] for e in d["entries"]) == len(_entries(c)) - 1
    assert all(e["bytes"] > 0 and e["kind"] in ("nlp", "solver", "maps", "curve", "seeds") for e in d["entries"])
    text = _cli("cache", "info", cache_dir=c).stdout
    assert str(c) in text and "stale" in text
    r = _cli("cache", "clear", "--json", cache_dir=c)
    assert json.loads(r.stdout)["removed"] == len(files)
    assert _entries(c) == []
    assert json.loads(_cli("cache", "info", "--json", cache_dir=c).stdout)["entries"] == []


def _write_entry(args) -> int:
    cache_dir, i = args
    os.environ["VINE_PLAN_CACHE_DIR"] = cache_dir
    big = bytes(range(256)) * 40_000  # 10 MB: a reader would see a half-written file if it could
    value = cache.cached("test", "shared-key", lambda: (i, big))
    assert value[1] == big
    return value[0]


def test_concurrent_writers_never_leave_a_partial_entry(tmp_path):
    with ProcessPoolExecutor(4) as pool:
        got = list(pool.map(_write_entry, [(str(tmp_path), i) for i in range(16)]))
    assert len(got) == 16
    (entry,) = list(tmp_path.rglob("test-*.bin"))
    assert cache._read(entry) is not None
    assert not list(tmp_path.rglob("*.tmp")), "a temporary file was left behind"


CANDIDATES = sorted(f"{s}/{m}" for s in ("fingers_120", "fingers_70") for m in ("enclosure", "fingertip"))


def test_cache_fill_without_compiling_serializes_every_solver(tmp_path):
    r = _cli("cache", "fill", "--no-compile", "--json", cache_dir=tmp_path)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["solvers"] == {c: "serialized" for c in CANDIDATES}
    assert len(list(tmp_path.rglob("nlp-*.bin"))) == 4 and len(list(tmp_path.rglob("solver-*.bin"))) == 4
    assert not list(tmp_path.rglob("*.so"))


@pytest.fixture(scope="module")
def compiled_cache(tmp_path_factory):
    from vine_plan.planning.nlp_compile import compiler

    if compiler() is None:
        pytest.skip("no C compiler on this machine: the solvers stay serialized")
    c = tmp_path_factory.mktemp("compiled") / "c"
    r = _cli("cache", "fill", "--json", cache_dir=c)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["solvers"] == {k: "compiled" for k in CANDIDATES}
    assert len(list(c.rglob("nlp-*.so"))) == 4
    return c


def test_compiled_solvers_plan_exactly_what_the_serialized_ones_plan(compiled_cache, three_runs, tmp_path):
    _, plans = three_runs
    out = tmp_path / "plan.json"
    r = _cli("grasp", OBJECT, "-o", str(out), cache_dir=compiled_cache)
    assert r.returncode == 0, r.stderr
    assert _plan_without_timings(out) == _plan_without_timings(plans["off"])


def test_a_damaged_library_is_never_loaded(compiled_cache, three_runs, tmp_path):
    import shutil

    _, plans = three_runs
    c = tmp_path / "c"
    shutil.copytree(compiled_cache, c)
    for so in c.rglob("*.so"):
        blob = bytearray(so.read_bytes())
        blob[len(blob) // 3] ^= 0x01
        so.write_bytes(bytes(blob))
    out = tmp_path / "plan.json"
    r = _cli("grasp", OBJECT, "-o", str(out), cache_dir=c)
    assert r.returncode == 0, r.stderr
    assert _plan_without_timings(out) == _plan_without_timings(plans["off"])
    assert not list(c.rglob("*.so")) and not list(c.rglob("lib-*.bin")), "a damaged library was kept"


def test_a_library_that_computes_anything_else_fails_the_bit_check(compiled_cache, robot):
    """The check that admits a compiled library is real: the library of another candidate's NLP
    (same sizes would be needed to even run; the two enclosure NLPs have them) is refused, its own
    is admitted."""
    from vine_plan.planning.grasp_nlp import build_grasp_nlp, nlp_cache_key
    from vine_plan.planning.nlp_compile import check

    own = build_grasp_nlp(robot, "fingers_70", "enclosure").solver
    other = build_grasp_nlp(robot, "fingers_120", "enclosure").solver
    (lib,) = compiled_cache.rglob(f"nlp-{nlp_cache_key('fingers_70', 'enclosure')}.so")
    assert check(own, lib) == ""
    assert "differs" in check(other, lib)


def _kinds(c: Path, kind: str) -> list[Path]:
    return sorted(c.rglob(f"{kind}-*.bin"))


@pytest.mark.parametrize("kind", ["nlp", "solver", "seeds", "maps", "curve"])
def test_a_whole_entry_copied_under_another_name_is_refused(three_runs, tmp_path, kind):
    """Each entry says what it is: a valid entry of another candidate, design or curve in its place
    is rebuilt, never used."""
    import shutil

    src, plans = three_runs
    c = tmp_path / "c"
    shutil.copytree(src / "c", c)
    files = _kinds(c, kind)
    assert len(files) >= 2
    first = files[0].read_bytes()
    for f in files[1:]:
        f.write_bytes(first)
    out = tmp_path / "plan.json"
    r = _cli("grasp", OBJECT, "-o", str(out), cache_dir=c)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    assert _plan_without_timings(out) == _plan_without_timings(plans["off"])
    # the default plan leaves the fingertip candidates unsolved (their bound is below the choice):
    # deciding every candidate loads every solver, so every misplaced entry is met and rebuilt
    r = _cli("grasp", OBJECT, "--all-candidates", "-o", str(tmp_path / "all.json"), cache_dir=c)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    info = json.loads(_cli("cache", "info", "--json", cache_dir=c).stdout)
    assert all(e["valid"] for e in info["entries"]), [e["file"] for e in info["entries"] if not e["valid"]]


def test_a_file_larger_than_any_entry_is_not_read(three_runs, tmp_path):
    import shutil

    src, plans = three_runs
    c = tmp_path / "c"
    shutil.copytree(src / "c", c)
    (victim,) = [p for p in _kinds(c, "solver") if "fingers_70-enclosure" in p.name]
    with open(victim, "wb") as f:
        f.truncate(2**40)  # a sparse terabyte: reading it would never end
    out = tmp_path / "plan.json"
    r = _cli("grasp", OBJECT, "-o", str(out), cache_dir=c)
    assert r.returncode == 0, r.stderr
    assert _plan_without_timings(out) == _plan_without_timings(plans["off"])
    assert victim.stat().st_size < 2**30


def test_cache_info_marks_damaged_entries(three_runs, tmp_path):
    import shutil

    src, _ = three_runs
    c = tmp_path / "c"
    shutil.copytree(src / "c", c)
    bad = _kinds(c, "maps")[0]
    bad.write_bytes(b"garbage")
    d = json.loads(_cli("cache", "info", "--json", cache_dir=c).stdout)
    flags = {e["file"]: e["valid"] for e in d["entries"]}
    assert flags.pop(str(bad.relative_to(c))) is False and all(flags.values())
    assert "damaged" in _cli("cache", "info", cache_dir=c).stdout


def test_cache_fill_refuses_a_cache_it_cannot_keep(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache folder would be")
    r = _cli("cache", "fill", "--no-compile", cache_dir=blocker / "c")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "cannot be written" in r.stderr
    r = _cli("cache", "fill", "--no-compile", "--json", cache_dir=tmp_path / "c", enabled=False)
    assert r.returncode == 2 and "VINE_PLAN_CACHE is off" in json.loads(r.stdout)["error"]
    assert json.loads(_cli("cache", "info", "--json", cache_dir=blocker / "c").stdout)["writable"] is False


def test_a_library_and_its_record_moved_to_another_candidate_are_not_loaded(compiled_cache, three_runs, tmp_path):
    import shutil

    _, plans = three_runs
    c = tmp_path / "c"
    shutil.copytree(compiled_cache, c)
    libs = sorted(c.rglob("nlp-*.so"))
    recs = sorted(c.rglob("lib-*.bin"))
    a, b = libs[0].read_bytes(), libs[1].read_bytes()
    libs[0].write_bytes(b), libs[1].write_bytes(a)
    ra, rb = recs[0].read_bytes(), recs[1].read_bytes()
    recs[0].write_bytes(rb), recs[1].write_bytes(ra)
    out = tmp_path / "plan.json"
    r = _cli("grasp", OBJECT, "-o", str(out), cache_dir=c)
    assert r.returncode == 0, r.stderr
    assert _plan_without_timings(out) == _plan_without_timings(plans["off"])
