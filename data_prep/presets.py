"""Sample-size presets of the two model families and CLI -> `SampleConfig`."""

from __future__ import annotations

import argparse
import dataclasses

from unitraj_awta.data.samples import SampleConfig

# UniTraj's sizes (docs/method.md §8); the window and map range are shared.
PRESETS: dict[str, dict] = {
    "wayformer": {"max_agents": 32, "max_polylines": 384, "max_points": 30, "map_selection": "box"},
    "mtr": {"max_agents": 64, "max_polylines": 768, "max_points": 20, "map_selection": "split"},
}


def _parse_value(field: dataclasses.Field, text: str):
    if text.lower() in ("none", "null"):
        return None
    kind = str(field.type)
    if "tuple" in kind:
        items = [t for t in text.strip("()[]").split(",") if t]
        return tuple(float(t) for t in items) if "float" in kind else tuple(items)
    if "int" in kind:
        return int(text)
    if "float" in kind:
        return float(text)
    return text


def sample_config_from_args(args: argparse.Namespace) -> SampleConfig:
    values = dict(PRESETS[args.preset])
    # real datasets default to UniTraj's window (current frame 20 of the raw frames), like conf/data
    if getattr(args, "source", "synthetic") != "synthetic":
        values["current_frame"] = 20
    if args.current_frame is not None:
        values["current_frame"] = args.current_frame
    fields = {f.name: f for f in dataclasses.fields(SampleConfig)}
    for item in args.set:
        key, _, text = item.partition("=")
        if key not in fields or not _:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE with KEY in {sorted(fields)}")
        values[key] = _parse_value(fields[key], text)
    return SampleConfig(**values)
