"""The inputs users write, fuzzed: any recipe override either trains or is refused before training
in one line naming its key; the report over broken run folders names what it skips."""

import contextlib
import io
import json
import math
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from chapter_trl.cli import main
from chapter_trl.report.write import write_report
from chapter_trl.schema import schema
from chapter_trl.sections import keys

# the budget, last on the line so it wins: a fuzzed run is a few hundred frames at most
SHORT = [
    "total_frames=300",
    "collector.init_random_frames=100",
    "eval.every_episodes=1000",
    "logger.progress=false",
    "logger.wandb.mode=disabled",
    "checkpoint.keep_final=false",
]
PINNED = {o.partition("=")[0] for o in SHORT} | {"run_dir", "resume", "device", "eval.episodes"}
NAMES = sorted(k.name for k in keys(schema("dqn")) if k.name not in PINNED)
ODD = st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0, -1, 1, 2**31, 10**30]),
    st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=False),  # runs flush them
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -0.0, 1e-300]),
    st.sampled_from(["", "abc", "null", "true", "[]", "[1, -2]", "{}", "1e400", "' '"]),
    st.booleans(),
)


def _written(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float) and not math.isfinite(value):
        return {math.inf: "inf", -math.inf: "-inf"}.get(value, "nan")
    return str(value)


def _run(args: list[str]) -> tuple[object, str, str]:
    """The command line in this process: (exit status or message, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    status = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(args)
        except SystemExit as stop:
            status = stop.code
    return status, out.getvalue(), err.getvalue()


@settings(
    max_examples=30,
    deadline=None,
    derandomize=True,  # the same cases every run: a failure here is reproducible
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(key=st.sampled_from([*NAMES, "replay.stratgy", "no_such_key"]), value=ODD)
def test_an_override_trains_or_is_refused_in_one_line_naming_its_key(key, value, tmp_path):
    run_dir = tmp_path / f"run-{abs(hash((key, repr(value))))}"
    override = f"{key}={_written(value)}"
    status, out, err = _run(["dqn", override, *SHORT, f"run_dir={run_dir}"])
    assert "Traceback" not in err
    if status in (0, None):  # accepted: it trained its few hundred frames
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["frames"] == 300, override
        return
    if isinstance(status, str) and status.startswith("error: non-finite"):
        # accepted, and it diverged (a learning rate of 1e5): the guard stopped it in one line
        assert "\n" not in status and "at update" in status, (override, status)
        return
    assert isinstance(status, str) and status.startswith("error: "), (override, status)
    assert "\n" not in status, (override, status)  # one line
    assert key in status or key.rsplit(".", 1)[-1] in status, (override, status)
    assert not (run_dir / "logs").exists()  # refused before training


# --- the report over broken run folders ---------------------------------------------------------
STUDY = Path(__file__).resolve().parents[1] / "results" / "minatar"
DAMAGEABLE = [
    "summary.json",
    "config.yaml",
    "logs/scalars/eval/mean_return.csv",
    "logs/scalars/eval/frames.csv",
    "logs/scalars/train/episode_return.csv",
]
JUNK = st.one_of(
    st.binary(max_size=40),
    st.sampled_from([b"", b"{", b"[]", b"null", b"12,3", b"1,2\n3", b"1,2\n,,\n", b"a: [1"]),
)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    copy = tmp_path_factory.mktemp("study") / "minatar"
    shutil.copytree(STUDY, copy, ignore=shutil.ignore_patterns("figures", "report.md"))
    return copy


@settings(
    max_examples=30,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(name=st.sampled_from(DAMAGEABLE), junk=JUNK, delete=st.booleans())
def test_the_report_over_a_damaged_run_lists_it_as_skipped_or_reads_it_whole(
    name, junk, delete, study
):
    from chapter_trl.report.io import load_design, load_runs

    run = sorted((study / "runs").glob("*[!k]"))[0]  # a finished run (not a lock file)
    path = run / name
    kept = path.read_bytes()
    try:
        path.unlink() if delete else path.write_bytes(junk)
        runs, notes = load_runs(study, load_design(study))
        listed = [n for n in notes if n.startswith(f"`{run.name}`")]
        if listed:  # skipped, saying why (naming the file when the file is the reason)
            assert run.name not in {r.folder.name for r in runs.values()}
            assert "not finished" in listed[0] or "unreadable, skipped" in listed[0]
        else:  # used: only where what is there now still reads as a run
            assert not delete or name.endswith(".csv")  # a log never written: an empty curve
            _reads_as_a_run(run)
        write_report(study, None, None, ())  # and the report is written either way
    finally:
        path.write_bytes(kept)


def _reads_as_a_run(run: Path) -> None:
    from omegaconf import OmegaConf

    from chapter_trl.runlog import read_scalar_rows

    assert isinstance(json.loads((run / "summary.json").read_text()), dict)
    assert OmegaConf.load(run / "config.yaml").collector.init_random_frames is not None
    for csv in (run / "logs" / "scalars").rglob("*.csv"):
        read_scalar_rows(csv)  # raises on a row that is not step,value
