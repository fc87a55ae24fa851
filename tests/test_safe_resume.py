"""Resuming a run folder someone else wrote runs no code, and a damaged checkpoint is caught.

A crafted file is what an attacker would leave: a pickle whose loading creates a file, with the
manifest and the pointer updated to match it (so integrity checks alone would pass it).
"""

import hashlib
import json
from pathlib import Path

import pytest
import torch

from chapter_trl.algos.dqn import make_agent
from chapter_trl.checkpoint import MANIFEST, CheckpointError, read_checkpoint
from chapter_trl.loop import train
from tests.helpers.replay_data import assert_same_samples, build_buffer, fill_buffer, next_samples
from tests.helpers.runs import CreatesAFile, csv_rows, train_stopped_after

SHORT = [
    "total_frames=768",
    "collector.init_random_frames=256",
    "checkpoint.every_frames=256",
    "stop_on_convergence=false",
    "eval.every_episodes=1000",
    "logger.every_updates=1",
]


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _latest(run: Path) -> Path:
    return run / json.loads((run / "checkpoint.json").read_text())["latest"]


def _rewrite_manifest(run: Path, change) -> None:
    """``change`` the latest checkpoint's manifest (a dict, in place) and update the pointer's
    hash of it to match, as someone handing over a doctored run folder would."""
    folder = _latest(run)
    manifest = json.loads((folder / MANIFEST).read_text())
    change(manifest)
    (folder / MANIFEST).write_text(json.dumps(manifest))
    pointer = json.loads((run / "checkpoint.json").read_text())
    pointer["sha256"] = _sha256(folder / MANIFEST)
    (run / "checkpoint.json").write_text(json.dumps(pointer))


def _forge(run: Path, name: str, payload: bytes) -> Path:
    """Put ``payload`` at ``name`` in the latest checkpoint, its manifest and the pointer made
    to match."""
    path = _latest(run) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(payload)
    entry = {"size": len(payload), "sha256": _sha256(path)}
    _rewrite_manifest(run, lambda manifest: manifest["files"].__setitem__(name, entry))
    return path


@pytest.fixture
def stopped(tmp_path, dqn_cfg, monkeypatch):
    """A memmap-buffer CP run stopped by a signal (its last checkpoint where it stopped, the one
    before at a multiple of 256 frames), and the config that resumes it."""

    def run(*extra):
        cfg = dqn_cfg(*SHORT, "replay.strategy=cp", "replay.storage=memmap", *extra)
        summary = train_stopped_after(40, cfg, make_agent, monkeypatch)
        assert summary["stopped_early"]
        return dqn_cfg(*SHORT, "replay.strategy=cp", "replay.storage=memmap", "resume=auto", *extra)

    return run


@pytest.mark.parametrize(
    "name",
    ["state.pt", "buffer/sampler/latest.pt", "buffer/prefetch.pkl", "buffer/storage/other.pickle"],
)
def test_a_crafted_checkpoint_is_refused_naming_the_file_and_runs_no_code(
    name, stopped, tmp_path, capsys
):
    resume = stopped()
    victim = tmp_path / "created-by-the-pickle"
    forged = _forge(tmp_path / "run", name, _pickled(CreatesAFile(victim), tmp_path))
    with pytest.raises(CheckpointError) as refused:
        train(resume, make_agent)
    assert f"{forged}" in str(refused.value) and "loading would run" in str(refused.value)
    assert not victim.exists()
    # the previous checkpoint was intact, but a folder holding a forged file is refused whole:
    # falling back would hide it
    assert "previous" not in capsys.readouterr().err


def _pickled(obj, tmp_path: Path) -> bytes:
    torch.save(obj, tmp_path / "payload")  # a torch file is a zip holding the pickle
    return (tmp_path / "payload").read_bytes()


def test_every_file_a_checkpoint_holds_loads_without_running_code(stopped, tmp_path):
    stopped()
    folder = _latest(tmp_path / "run")
    files = sorted(p for p in folder.rglob("*") if p.is_file())
    assert {p.suffix for p in files} <= {".pt", ".json", ".memmap"}
    for p in files:
        if p.suffix == ".pt":
            assert torch.serialization.get_unsafe_globals_in_checkpoint(p) == [], p
    listed = set(json.loads((folder / MANIFEST).read_text())["files"])
    assert listed == {str(p.relative_to(folder)) for p in files} - {MANIFEST}


@pytest.mark.parametrize(
    "task,strategy",
    [("CartPole-v1", "p"), ("LunarLander-v3-goal", "chp"), ("BitFlip-8", "h")],
)
def test_every_strategys_state_loads_with_weights_only(task, strategy, dqn_cfg, tmp_path):
    train(dqn_cfg("total_frames=400", "collector.init_random_frames=200",
                  "stop_on_convergence=false", f"task={task}", f"replay.strategy={strategy}"),
          make_agent)  # fmt: skip
    state = _latest(tmp_path / "run") / "state.pt"
    assert torch.serialization.get_unsafe_globals_in_checkpoint(state) == []
    assert read_checkpoint(tmp_path / "run")[0]["progress"]["frames"] == 400


def _truncate(p: Path) -> None:
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _flip_a_byte(p: Path) -> None:
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x01
    p.write_bytes(bytes(data))


def _extra(p: Path) -> None:
    (p.parent / "left-over.json").write_text("{}")


@pytest.mark.parametrize(
    "damage,name,named",
    [
        (_truncate, "state.pt", r"state.pt is truncated or corrupt: \d+ bytes where the manifest"),
        (_flip_a_byte, "buffer/storage/observation.memmap", r"observation.memmap is corrupt"),
        (Path.unlink, "buffer/sampler/latest.pt", r"latest.pt is missing"),
        (_extra, "state.pt", r"left-over.json is not in the checkpoint's manifest"),
    ],
)
def test_a_damaged_latest_checkpoint_gives_way_to_the_previous_which_resumes_exactly(
    damage, name, named, stopped, tmp_path, dqn_cfg, capsys
):
    resume = stopped()
    previous = json.loads((tmp_path / "run" / "checkpoint.json").read_text())["previous"]
    damage(_latest(tmp_path / "run") / name)
    capsys.readouterr()
    summary = train(resume, make_agent)
    said = capsys.readouterr().err
    assert summary["frames"] == 768 and not summary["stopped_early"]
    assert "resuming from the previous checkpoint" in said
    assert f"(frame {previous['frames']})" in said
    assert __import__("re").search(named, said)
    train(dqn_cfg(*SHORT, "replay.strategy=cp", "replay.storage=memmap",
                  f"run_dir={tmp_path / 'whole'}"), make_agent)  # fmt: skip
    assert csv_rows(tmp_path / "run") == csv_rows(tmp_path / "whole")


def test_with_both_checkpoints_damaged_the_resume_is_refused_naming_each(stopped, tmp_path):
    resume = stopped()
    run = tmp_path / "run"
    pointer = json.loads((run / "checkpoint.json").read_text())
    for folder in (pointer["latest"], pointer["previous"]["latest"]):
        _truncate(run / folder / "state.pt")
    kept = {p: p.read_bytes() for p in run.rglob("*") if p.is_file() and "logs" not in p.parts}
    with pytest.raises(CheckpointError) as refused:
        train(resume, make_agent)
    assert str(refused.value).count("state.pt is truncated or corrupt") == 2
    assert all(p.read_bytes() == data for p, data in kept.items())  # left as they were


def test_another_versions_checkpoint_is_resumed_saying_so(stopped, tmp_path, capsys):
    resume = stopped()
    _rewrite_manifest(tmp_path / "run", lambda m: m["versions"].__setitem__("torchrl", "0.14.0"))
    capsys.readouterr()
    assert train(resume, make_agent)["frames"] == 768
    said = capsys.readouterr().err
    assert "torchrl 0.14.0" in said and f"torchrl {__import__('torchrl').__version__}" in said


def test_a_checkpoint_of_the_pickling_format_is_refused_saying_why(stopped, tmp_path):
    resume = stopped()
    pointer_path = tmp_path / "run" / "checkpoint.json"
    pointer = json.loads(pointer_path.read_text())
    old = {k: pointer[k] for k in ("latest", "frames")} | {"sha256": "0" * 64}  # format 1's
    pointer_path.write_text(json.dumps(old))
    with pytest.raises(CheckpointError, match="earlier chapter_trl.*pickle.*start the run over"):
        train(resume, make_agent)


def test_a_buffer_folder_holding_a_pickle_is_refused_by_loads(tmp_path):
    rb = build_buffer("cp", storage="memmap")
    fill_buffer(rb)
    rb.dumps(tmp_path / "rb")
    assert not (tmp_path / "rb" / "prefetch.pkl").exists()  # TorchRL's dumps would write one
    copy = build_buffer("cp", storage="memmap")
    copy.loads(tmp_path / "rb")
    assert_same_samples(next_samples(rb, 3), next_samples(copy, 3))
    victim = tmp_path / "created"
    (tmp_path / "rb" / "prefetch.pkl").write_bytes(_pickled(CreatesAFile(victim), tmp_path))
    with pytest.raises(ValueError, match=r"holds prefetch.pkl: a saved buffer holds"):
        build_buffer("cp", storage="memmap").loads(tmp_path / "rb")
    assert not victim.exists()
