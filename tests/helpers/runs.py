"""What the resume and fault tests compare runs by, and the crafted file they hand a loader."""

from pathlib import Path

from chapter_trl.loop import StopRequest, train


def csv_rows(run_dir: Path) -> dict[str, list[str]]:
    """Every CSV's rows; for wall-clock figures (fps) only their steps."""
    scalars = Path(run_dir) / "logs" / "scalars"
    rows = {}
    for path in scalars.rglob("*.csv"):
        lines = path.read_text().splitlines()
        if path.name == "fps.csv":
            lines = [line.split(",")[0] for line in lines]
        rows[str(path.relative_to(scalars))] = lines
    return rows


class CreatesAFile:
    """What a crafted pickle can do when loaded: call any function (here, create a file)."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (str(self.path), "w"))


def stop_after(batches: int) -> type[StopRequest]:
    """The loop's stop request, as if SIGTERM came during the ``batches``-th batch."""

    class StopAfter(StopRequest):
        @property
        def requested(self) -> bool:
            self._reads += 1
            return self._reads >= batches

        @requested.setter
        def requested(self, value: bool) -> None:
            self._reads = 0

    return StopAfter


def train_stopped_after(batches: int, cfg, make_agent, monkeypatch) -> dict:
    """A run of ``cfg`` stopped as if SIGTERM came during its ``batches``-th batch (it
    checkpoints and returns its summary); train ``cfg`` again to resume it."""
    with monkeypatch.context() as m:
        m.setattr("chapter_trl.loop.StopRequest", stop_after(batches))
        return train(cfg, make_agent)
