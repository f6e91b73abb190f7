"""`machine.json`: each launch of a run names its CPU, torch's kernel set, torch and GPU; a resume on another
machine is flagged (float results of one seed differ between kernel sets)."""

import json
import logging

import torch

import train
from unitraj_awta import machine


def _launch(**kw):
    return {"started": "2026-12-24T21:00:00+00:00", "resumed": False, "cpu": "AMD EPYC", "cores": 2,
            "threads": 1, **kw}


def test_note_launch_appends_this_machine_and_leaves_no_temporary_file(tmp_path):
    first = machine.note_launch(tmp_path, resumed=False)
    launches = machine.note_launch(tmp_path, resumed=True)
    assert launches[0] == first[0] and [e["resumed"] for e in launches] == [False, True]
    assert json.loads((tmp_path / machine.MACHINE_FILE).read_text()) == launches
    last = launches[-1]
    # one VM model name can hide CPUs of other generations: the kernel set is what decides the rounding
    assert last["kernels"] == torch.backends.cpu.get_cpu_capability() and last["torch"] == torch.__version__
    assert last["cpu"] == machine.cpu_name() and last["threads"] == torch.get_num_threads()
    assert last["gpu"] is None  # no device given: a CPU run
    if torch.cuda.is_available():
        on_gpu = machine.note_launch(tmp_path, resumed=True, device=torch.device("cuda", 0))[-1]
        assert on_gpu["gpu"] == torch.cuda.get_device_name(0)
    assert [p.name for p in tmp_path.iterdir()] == [machine.MACHINE_FILE]


def test_read_launches_of_a_missing_or_broken_file_is_empty(tmp_path):
    assert machine.read_launches(tmp_path / "missing") == []
    (tmp_path / machine.MACHINE_FILE).write_text("[{\"cpu\": ")
    assert machine.read_launches(tmp_path) == []
    # a broken file is replaced by this launch, not a reason to stop the run
    assert len(machine.note_launch(tmp_path, resumed=True)) == 1


def test_machine_change_compares_only_the_fields_both_launches_recorded():
    avx512 = _launch(kernels="AVX512", torch="2.13.0+cpu", gpu=None)
    assert machine.machine_change([avx512]) is None
    assert machine.machine_change([avx512, dict(avx512, started="later", resumed=True)]) is None
    # torch's sums are split over its threads: another thread count rounds differently
    assert machine.machine_change([avx512, dict(avx512, threads=2)]) == "threads 1 -> 2"
    assert machine.machine_change([avx512, dict(avx512, kernels="AVX2")]) == "kernels 'AVX512' -> 'AVX2'"
    # a launch from before the kernel set was recorded cannot be told apart on it
    assert machine.machine_change([_launch(), avx512]) is None
    assert machine.machine_change([_launch(), dict(avx512, cpu="Intel Xeon")]) == "cpu 'AMD EPYC' -> 'Intel Xeon'"


def test_run_machines_names_each_launchs_kernels_and_marks_launches_from_before_they_were_recorded(tmp_path):
    (tmp_path / machine.MACHINE_FILE).write_text(json.dumps([_launch(), _launch(kernels="AVX512", resumed=True)]))
    assert machine.run_machines(tmp_path) == ["AMD EPYC, AVX512", "AMD EPYC, kernels not recorded"]
    assert machine.run_machines(tmp_path / "missing") == []


def test_train_warns_when_a_run_resumes_on_another_kernel_set(tmp_path, caplog):
    here = machine.this_machine()
    other = _launch(**{**here, "kernels": "NOT_" + here["kernels"]})
    run = tmp_path / "run"
    run.mkdir()
    (run / machine.MACHINE_FILE).write_text(json.dumps([other]))
    ckpt = str(run / "checkpoints" / "last.ckpt")
    with caplog.at_level(logging.WARNING, logger="train"):
        train.note_machine(run, ckpt)
    assert "resumed on another machine (kernels 'NOT_" in caplog.text
    assert len(machine.read_launches(run)) == 2

    # resumed into a new folder: compared with the launches of the checkpoint's own run folder
    caplog.clear()
    (tmp_path / "elsewhere").mkdir()
    with caplog.at_level(logging.WARNING, logger="train"):
        train.note_machine(tmp_path / "elsewhere", ckpt)
    assert "resumed on another machine" in caplog.text

    # a new run, or a resume on the same machine, says nothing
    caplog.clear()
    (tmp_path / "fresh").mkdir()
    with caplog.at_level(logging.WARNING, logger="train"):
        train.note_machine(tmp_path / "fresh", None)
        train.note_machine(tmp_path / "fresh", str(tmp_path / "fresh" / "checkpoints" / "last.ckpt"))
    assert caplog.text == ""
