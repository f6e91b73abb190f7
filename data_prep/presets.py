"""The sample config of a cache, composed from conf/ as training composes it (`python -m data_prep --preset`).

The presets are the files of conf/data/sample/ (wayformer, mtr, synthetic); the window (current frame)
comes from the source's conf/data/<source>.yaml, and ``--set KEY=VALUE`` items are Hydra overrides of
``data.sample`` (values in Hydra's override syntax: ``max_agents=16``, ``center_offset=[30,0]``,
``object_types=[VEHICLE,CYCLIST]``, ``current_frame=null``). So ``python -m data_prep av2 --preset mtr``
writes the cache that ``python train.py data=av2 data/sample=mtr`` reads.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from unitraj_awta.data.samples import SampleConfig

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"
#: the primary config of this CLI (data=<source>, data/sample=<preset>)
CONFIG_NAME = "data_prep"
#: the keys --set may name: the fields of SampleConfig
SAMPLE_KEYS = tuple(f.name for f in dataclasses.fields(SampleConfig))
#: their annotations, for messages ("int", "tuple[float, float]", "int | None")
FIELD_TYPES = {f.name: str(f.type) for f in dataclasses.fields(SampleConfig)}
SET_SYNTAX = "Hydra's override syntax: lists as [a,b], None as null"


def preset_names() -> list[str]:
    """The sample presets: conf/data/sample/<name>.yaml."""
    return sorted(p.stem for p in (CONF_DIR / "data" / "sample").glob("*.yaml"))


def sample_overrides(settings: Iterable[str]) -> list[str]:
    """``KEY=VALUE`` items (KEY a SampleConfig field) -> Hydra overrides ``data.sample.KEY=VALUE``."""
    out = []
    for item in settings:
        key, sep, _ = item.partition("=")
        if not sep or key not in SAMPLE_KEYS:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE with KEY in {sorted(SAMPLE_KEYS)} ({SET_SYNTAX})")
        out.append(f"data.sample.{item}")
    return out


def compose_sample(source: str, preset: str, settings: Iterable[str] = ()) -> DictConfig:
    """``data.sample`` of conf/data_prep.yaml with ``data=<source> data/sample=<preset>`` and `settings`.

    Inside a running Hydra app or compose context (over conf/) it composes there; otherwise it opens one
    on conf/ for the call.
    """
    overrides = [f"data={source}", f"data/sample={preset}", *sample_overrides(settings)]
    try:
        if GlobalHydra.instance().is_initialized():
            return compose(CONFIG_NAME, overrides).data.sample
        with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
            return compose(CONFIG_NAME, overrides).data.sample
    except HydraException as exc:  # an unknown preset or source, a value Hydra cannot parse
        raise ValueError(f"sample config ({' '.join(overrides)}): {exc}") from None


def typed_sample_config(values: Mapping[str, Any]) -> SampleConfig:
    """`values` checked against the field types of `SampleConfig` (ints, floats, lists) -> SampleConfig;
    a value of the wrong type is refused naming its key (``max_agents=abc``, ``object_types=TRUCK``)."""
    try:
        typed = OmegaConf.merge(OmegaConf.structured(SampleConfig), values)
    except OmegaConfBaseException as exc:
        key = str(exc.full_key)
        kind = FIELD_TYPES.get(key, "a SampleConfig field")
        raise ValueError(f"sample config key {key}={values.get(key)!r}: must be {kind} ({SET_SYNTAX})") from None
    return SampleConfig.from_dict(OmegaConf.to_container(typed))


def sample_config(preset: str = "wayformer", *settings: str, source: str = "synthetic") -> SampleConfig:
    """The `SampleConfig` of train.py's ``data=<source> data/sample=<preset> data.sample.KEY=VALUE ...``.

    `source` picks conf/data/<source>.yaml, i.e. the window: ``current_frame`` 20 (UniTraj's) for av2,
    womd and scenarionet, null (the scene's own) for synthetic. E.g. ``sample_config("mtr", source="av2")``
    is the paper's MTR sample on AV2, ``sample_config("wayformer", "max_agents=16")`` a smaller one.
    """
    return typed_sample_config(compose_sample(source, preset, settings))


def sample_config_from_args(args: argparse.Namespace) -> SampleConfig:
    """The CLI's sample config: ``--preset``, the source's window, ``--current-frame``, then ``--set``."""
    settings = [] if args.current_frame is None else [f"current_frame={args.current_frame}"]
    return sample_config(args.preset, *settings, *args.set, source=getattr(args, "source", "synthetic"))
