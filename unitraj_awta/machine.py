"""Which machine a run trained on: ``<run_dir>/machine.json``, one entry per launch (a resumed run adds one).

Float results of one config and one seed are the same only on one kind of CPU: cloud VMs often report one
model name ("AMD EPYC") for CPUs of different generations, and torch's kernels for AVX2 and AVX512 round
differently, so two runs of a seed on two kernel sets drift apart as far as two seeds do (docs/method.md
§7.9). Each entry therefore names the CPU, torch's kernel set and version, its thread count, and the GPU
when one is used.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
from pathlib import Path

import torch

from unitraj_awta.atomic_io import write_json_atomic

MACHINE_FILE = "machine.json"

#: the fields two launches must share for their float results to be comparable bit for bit (the thread count
#: too: torch splits its sums over the threads, so one sum of 64 x 256 rows rounds differently on 1 and 2)
SAME_NUMBERS = ("cpu", "kernels", "torch", "threads", "gpu")


def cpu_name() -> str:
    """The CPU's model name (Linux /proc/cpuinfo; `platform.processor()` elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def cpu_kernels() -> str:
    """The instruction set torch's CPU kernels use here (`AVX512`, `AVX2`, `DEFAULT`, ...)."""
    return str(torch.backends.cpu.get_cpu_capability())


def this_machine(device: torch.device | None = None) -> dict:
    """This process's machine: CPU, kernel set, torch version, cores, torch threads, and the GPU's name when
    `device` (the one the run trains on) is a CUDA device, else None."""
    gpu = torch.cuda.get_device_name(device) if device is not None and device.type == "cuda" else None
    return {"cpu": cpu_name(), "kernels": cpu_kernels(), "torch": torch.__version__, "cores": os.cpu_count(),
            "threads": torch.get_num_threads(), "gpu": gpu}


def read_launches(run_dir: str | Path) -> list[dict]:
    """The launches recorded in `run_dir`'s `MACHINE_FILE` (empty when it is missing or unreadable: the file
    only informs, it never stops a run)."""
    try:
        entries = json.loads((Path(run_dir) / MACHINE_FILE).read_text())
    except (OSError, ValueError):
        return []
    return [e for e in entries if isinstance(e, dict)] if isinstance(entries, list) else []


def note_launch(run_dir: str | Path, resumed: bool, device: torch.device | None = None) -> list[dict]:
    """Append this launch (on `device`, see `this_machine`) to `run_dir`'s `MACHINE_FILE` (written to a
    temporary name, then renamed) and return all its launches, this one last."""
    path = Path(run_dir) / MACHINE_FILE
    entries = read_launches(run_dir)
    entries.append({"started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                    "resumed": resumed, **this_machine(device)})
    write_json_atomic(path, entries, indent=1)
    return entries


def machine_change(launches: list[dict]) -> str | None:
    """What differs between the last launch and the earlier ones of a run (`note_launch`'s list), in words;
    None when they agree. Fields an earlier launch did not record (runs from before 2026-12-24 lack
    `kernels`, `torch` and `gpu`) are not compared."""
    if len(launches) < 2:
        return None
    last = launches[-1]
    changes = sorted({f"{key} {e[key]!r} -> {last.get(key)!r}" for e in launches[:-1] for key in SAME_NUMBERS
                      if key in e and e[key] != last.get(key)})
    return "; ".join(changes) or None


def run_machines(run_dir: str | Path) -> list[str]:
    """The CPU models a run trained on, each with its kernel set (`"AMD EPYC, AVX512"`; `"..., kernels not
    recorded"` for launches from before the field), sorted; empty for runs without the file."""
    try:
        return sorted({f"{e['cpu']}, {e.get('kernels') or 'kernels not recorded'}"
                       for e in read_launches(run_dir)})
    except KeyError:
        return []
