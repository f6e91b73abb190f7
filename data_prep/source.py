"""The interface between a raw-format reader and the preprocessing pipeline.

A reader lists *work items* (independently readable units: a scenario directory, a record of a
TFRecord file, a ScenarioNet pickle) and turns one item into scenes. Bad input never raises out of
`read`: it yields a `Failure` naming the file, the record and the reason, so the pipeline can count
it and go on.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

from unitraj_awta.scene import Scene, SceneError

#: a `Scene.meta` key starting with this is a note on an accepted scene (e.g. "note:focal_track_without_rows"
#: -> what was odd); the pipeline counts notes by name in the manifest (`counts.scene_notes`, `notes`)
NOTE_PREFIX = "note:"


@dataclass(frozen=True)
class Failure:
    """One record that could not be turned into a scene (or a scene that yielded no usable sample)."""

    file: str
    record: str
    reason: str

    def to_dict(self) -> dict:
        return asdict(self)


class SceneSource(ABC):
    """A raw dataset as an ordered list of work items.

    `work_items()` must be deterministic (sorted) so shards are reproducible and resumable.
    Items are plain strings (picklable, JSON-able) such as a path or "path#record".
    """

    name: str = "source"
    #: work items per output shard (a shard is the unit of parallelism and of resume)
    items_per_shard: int = 64

    @abstractmethod
    def work_items(self) -> list[str]:
        """All work items, sorted. Raise `FileNotFoundError`/`ValueError` if the input is unusable
        (missing or empty directory): that is a run that cannot start, not a skipped record."""

    def settings(self) -> dict:
        """What selects this source's input (paths, seed, count...), JSON-able. Recorded in the cache's
        job file: a rerun into the same output resumes only a source with the very same settings."""
        return {}

    @abstractmethod
    def read(self, item: str) -> Iterator[Scene | Failure]:
        """Scenes of one item, in a fixed order; `Failure` for each bad record (never raise)."""

    @staticmethod
    def guarded(file: str, record: str, build: Callable[[], Scene | Failure],
                prefixes: tuple[tuple[type[Exception], str], ...] = ()) -> Scene | Failure:
        """``build()``, or the `Failure` of what it raised (`read` never raises): an exception of a kind in
        `prefixes` as that prefix + its message, a `SceneError` as its message (it names the problem),
        anything else as 'Type: message'."""
        try:
            return build()
        except Exception as e:
            for kind, prefix in prefixes:
                if isinstance(e, kind):
                    return Failure(file, record, prefix + str(e))
            if isinstance(e, SceneError):
                return Failure(file, record, str(e))
            return Failure(file, record, f"{type(e).__name__}: {e}")


class DirectorySource(SceneSource):
    """A source read from one input directory (AV2 split, ScenarioNet database); its path is its setting."""

    def __init__(self, input_dir: str | os.PathLike):
        self.input_dir = Path(input_dir).expanduser()

    def settings(self) -> dict:
        return {"input": os.path.abspath(self.input_dir)}
