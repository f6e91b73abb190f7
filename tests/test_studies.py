"""The WTA study harness (studies/): run bookkeeping, the report's tables, the run list."""

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from studies import plan
from studies import wta as study_wta
from unitraj_awta.atomic_io import write_npz_atomic


def _args(**kw):
    base = dict(seeds=[0], models=["wayformer_tiny"], T0s=[2.0, 10.0], rhos=[0.5, 0.65], linear=True,
                epochs=10, T0=10.0, rho=0.65)
    return SimpleNamespace(**{**base, **kw})


def test_grid_runs_every_schedule_once(monkeypatch):
    seen = []
    monkeypatch.setattr(study_wta, "_pool", lambda jobs, args: seen.extend(jobs) or 0)
    assert study_wta.cmd_grid(_args()) == 0
    tags = [j[4] for j in seen]
    # 2 x 2 exponential schedules + one linear per T0; (10, 0.65) is the main table's aWTA run (no tag)
    assert tags == ["_T2_rho0.5", "_T2_rho0.65", "_T2_linear", "_T10_rho0.5", "", "_T10_linear"]
    assert all(j[1] == "awta" for j in seen)
    assert seen[2][3] == ("loss.T0=2.0", "loss.schedule=linear", "loss.linear_end=10")
    assert seen[0][3] == ("loss.T0=2.0", "loss.rho=0.5", "loss.schedule=exp")
    assert [study_wta.is_grid(f"awta{t}") for t in tags] == [True, True, True, True, False, True]
    # other tags are not cells, even one that names a T0 (a model option run from T0 = 2 m)
    assert not any(study_wta.is_grid(t) for t in ("awta_late_lr", "awta_T2_detach_qc", "awta_auto", "wta_T2_rho0.7"))


def test_summary_counts_hypotheses_and_branches():
    import numpy as np

    ev = {"winner": np.array([0, 0, 1, 2]), "minFDE": np.array([1.0, 2.0, 3.0, 4.0]),
          "minADE": np.ones(4), "miss": np.array([0.0, 1.0, 1.0, 0.0]), "brier": np.ones(4),
          "cover": np.array([1.0, 0.0, 1.0, 1.0]), "label": np.array([0, 0, 1, 3])}
    row = study_wta.summarise(ev)
    # winners 0, 0, 1, 2: shares 1/2, 1/4, 1/4 -> exp(entropy) = 2^1.5
    assert row["eff_hyp"] == pytest.approx(2 ** 1.5)
    assert row["minFDE6"] == 2.5 and row["covered"] == 0.75
    assert row["MR_branch0"] == 0.5 and row["MR_branch1"] == 1.0 and math.isnan(row["MR_branch2"])
    assert row["n_branch3"] == 1
    assert row["medFDE_branch0"] == 1.5 and row["medFDE_branch3"] == 4.0 and math.isnan(row["medFDE_branch2"])
    assert row["least_won"] == 0.0  # modes 3-5 never win
    assert row["FDE_missed"] == 2.5  # samples 1 and 2 miss, at 2 and 3 m
    assert math.isnan(study_wta.summarise({**ev, "miss": np.zeros(4)})["FDE_missed"])
    every_mode_wins = {"winner": np.array([0, 1, 2, 3, 4, 5, 5, 5]), "label": np.zeros(8, int),
                       **{k: np.ones(8) for k in ("minFDE", "minADE", "miss", "brier", "cover")}}
    assert study_wta.summarise(every_mode_wins)["least_won"] == pytest.approx(1 / 8)


def test_report_fills_only_its_marked_blocks(tmp_path):
    doc = tmp_path / "B.md"
    doc.write_text("intro\n<!-- study:table -->\nold\n<!-- /study:table -->\nmiddle\n"
                   "<!-- study:other -->\nkeep\n<!-- /study:other -->\n")
    study_wta.fill_blocks(doc, {"table": "| new |", "sensitivity": "unused"})
    assert doc.read_text() == ("intro\n<!-- study:table -->\n| new |\n<!-- /study:table -->\nmiddle\n"
                               "<!-- study:other -->\nkeep\n<!-- /study:other -->\n")


def test_pool_makes_model_overrides_once_per_model_and_hands_them_to_every_run(monkeypatch, tmp_path):
    calls, cmds = [], []
    monkeypatch.setattr(study_wta, "model_overrides", lambda m, args: calls.append(m) or [f"model.x={m}"])
    monkeypatch.setattr(study_wta, "RESULTS", tmp_path)
    monkeypatch.setattr(study_wta.subprocess, "call", lambda cmd, **kw: cmds.append(cmd) or 0)
    args = SimpleNamespace(**_args().__dict__, parallel=2, tag="", set=["trainer.x=1"], schedule="exp",
                           train_scenes=5, val_scenes=2)
    jobs = [("mtr_tiny", "wta", 0), ("mtr_tiny", "awta", 0), ("wayformer_tiny", "wta", 1)]
    assert study_wta._pool(jobs, args) == 0
    assert sorted(calls) == ["mtr_tiny", "wayformer_tiny"]  # not once per run
    # every finished run is evaluated at once, in its own process: eval.npz is what the report reads
    evals = sorted(Path(c[-1]).name for c in cmds if c[1:4] == ["-m", "studies.wta", "evaluate"])
    assert evals == ["mtr_tiny__awta__s0", "mtr_tiny__wta__s0", "wayformer_tiny__wta__s1"]
    cmds = [c for c in cmds if "train.py" in c]
    by_dir = {next(a for a in c if a.startswith("hydra.sweep.subdir=")).split("=")[1]: c for c in cmds}
    assert set(by_dir) == {"mtr_tiny__wta__s0", "mtr_tiny__awta__s0", "wayformer_tiny__wta__s1"}
    assert "model.x=mtr_tiny" in by_dir["mtr_tiny__awta__s0"] and "trainer.x=1" in by_dir["mtr_tiny__awta__s0"]
    assert "model.x=wayformer_tiny" in by_dir["wayformer_tiny__wta__s1"]
    # only aWTA gets the temperature schedule
    assert "loss.T0=10.0" in by_dir["mtr_tiny__awta__s0"]
    assert not any(a.startswith("loss.T0") for a in by_dir["mtr_tiny__wta__s0"])


def test_cross_machine_pairs_names_runs_whose_wta_partner_trained_on_other_kernels(tmp_path):
    def launch(name, kernels):
        (tmp_path / name).mkdir()
        entry = {"started": "2026-12-24T21:00:00+00:00", "resumed": False, "cpu": "AMD EPYC", "cores": 2,
                 "threads": 1, **({"kernels": kernels} if kernels else {})}
        (tmp_path / name / "machine.json").write_text(json.dumps([entry]))
        return tmp_path / name

    runs = [launch("m__wta__s0", None), launch("m__ewta__s0", "AVX512"), launch("m__awta__s0", None),
            launch("m__wta_late_lr__s1", "AVX512"), launch("m__awta_late_lr__s1", "AVX512"),
            launch("m__dac__s1", "AVX512")]  # no plain WTA run of seed 1: nothing to compare it with
    table = {("m", "wta"): [], ("m", "ewta"): [], ("m", "awta"): [], ("m", "wta_late_lr"): [],
             ("m", "awta_late_lr"): [], ("m", "dac"): []}
    machines = {p.name: study_wta.run_machines(p) for p in runs}
    assert study_wta.cross_machine_pairs(table, machines) == ["m__ewta__s0"]


def test_epoch_seconds_is_the_median_of_the_logged_epochs():
    nan = float("nan")
    hist = [{"train_epoch_s": 30.0}, {"train_epoch_s": 31.0}, {"train_epoch_s": 120.0}, {"train_epoch_s": nan},
            {"epoch": 4.0}]
    assert study_wta.epoch_seconds(hist) == 31.0  # one epoch slowed by another job does not move it
    assert math.isnan(study_wta.epoch_seconds([{"epoch": 0.0}]))


def test_awta_auto_runs_awta_with_the_papers_rule(monkeypatch, tmp_path):
    cmds = []
    monkeypatch.setattr(study_wta, "RESULTS", tmp_path)
    monkeypatch.setattr(study_wta.subprocess, "call", lambda cmd, **kw: cmds.append(cmd) or 0)
    args = SimpleNamespace(**_args().__dict__, parallel=1, tag="", set=[], schedule="exp",
                           train_scenes=5, val_scenes=2)
    study_wta.launch("wayformer_tiny", "awta_auto", 0, args)
    study_wta.launch("mlp_reference", "wta", 0, args, model_args=study_wta.model_overrides("mlp_reference", args))
    auto, mlp = [c for c in cmds if "train.py" in c]
    assert "loss=awta" in auto and "loss.T0=auto" in auto and "loss.cool_by=0.66" in auto
    assert "loss.T0=10.0" not in auto  # the fixed schedule is not added on top
    assert "hydra.sweep.subdir=wayformer_tiny__awta_auto__s0" in auto
    assert "loss.regression=l2" in mlp and "model=mlp_reference" in mlp


def test_ratio_table_pairs_seeds_and_reference_rows_have_the_gain():
    table = {("m", "wta"): [{"seed": 0, "minFDE6": 10.0, "MR": 0.5}, {"seed": 1, "minFDE6": 8.0, "MR": 0.4}],
             ("m", "awta"): [{"seed": 1, "minFDE6": 4.0, "MR": 0.2}, {"seed": 0, "minFDE6": 12.0, "MR": 0.5},
                             {"seed": 2, "minFDE6": 1.0, "MR": 0.0}]}
    table[("m", "wta_late")] = [{"seed": 0, "minFDE6": 6.0, "MR": 0.25}]
    table[("m", "awta_late")] = [{"seed": 0, "minFDE6": 3.0, "MR": 0.5}]
    table[("m", "awta_auto")] = [{"seed": 1, "minFDE6": 6.0, "MR": 0.2}]
    keys = [("m", "awta"), ("m", "awta_auto"), ("m", "awta_late"), ("m", "wta"), ("m", "wta_late")]
    rows = study_wta.ratio_table(table, keys).splitlines()[2:]
    assert len(rows) == 3  # one per aWTA run, none for the WTA runs
    # seed 0: 12 / 10, seed 1: 4 / 8 (seed 2 has no WTA run): mean 0.85, std 0.495
    assert "| m | awta | wta | 2 | 0.850 ± 0.495 |" in rows[0] and "1 of 2 seeds" in rows[0]
    assert "| m | awta_auto | wta | 1 | 0.750 |" in rows[1]  # no wta_auto: the plain WTA run
    # a tagged aWTA run is paired with the WTA run of the same tag (same overrides), not with plain wta
    assert "| m | awta_late | wta_late | 1 | 0.500 | 2.000 |" in rows[2]
    refs = {"oracle": {"minFDE6": 1.0, "MR": 0.03}, "best_single": {"minFDE6": 13.0, "MR": 0.5},
            "constant_velocity": {"minFDE6": 25.0, "MR": 0.9}}
    lines = study_wta._reference_lines(refs, ["minFDE6", "MR", "gain", "eff_hyp"])
    assert lines[1] == "| reference | best_single | - | - | 13.00 | 0.500 | 0.50 | - |"
    assert lines[0].endswith("| 1.00 | 0.030 | 1.00 | - |") and lines[2].endswith("| 0.00 | - |")


def test_the_grid_heatmap_averages_only_the_seeds_every_cell_has():
    table = {("m", "awta"): [{"seed": 0}, {"seed": 1}, {"seed": 2}],
             ("m", "awta_T2_rho0.7"): [{"seed": 0}], ("m", "awta_T2_rho0.9"): [{"seed": 2}, {"seed": 0}]}
    assert study_wta.grid_seeds(table, list(table)) == {0}
    assert study_wta.grid_seeds(table, [("m", "awta"), ("m", "awta_T2_rho0.9")]) == {0, 2}
    assert study_wta.grid_seeds(table, []) == set()
    # a tagged run with other overrides has the default cell's T0 and rho, but it is not that cell
    keys = [("m", "awta"), ("m", "awta_late_lr"), ("m", "awta_T2_rho0.7"), ("m", "awta_T2_linear"), ("m", "awta_auto")]
    assert study_wta.grid_cells(keys) == [("m", "awta"), ("m", "awta_T2_rho0.7"), ("m", "awta_T2_linear")]


def test_fewer_hypotheses_sets_64_queries_with_nms_beside_the_6_query_awta_and_wta_runs(tmp_path):
    def st(method, queries=6, regression="nll"):
        return {"method": method, "queries": queries, "regression": regression}

    row = {"minADE6": 1.0, "minFDE6": 3.0, "MR": 0.4, "FDE_missed": 9.0, "brier_minFDE6": 3.5,
           "train_epoch_s": 100.0}
    settings = {("mtr_tiny", "awta"): st("awta"), ("mtr_tiny", "wta"): st("wta"),
                ("mtr_tiny", "awta_T2_rho0.7"): st("awta"),  # a grid cell: the sensitivity table's
                ("mtr_tiny", "wta_l2"): st("wta", regression="l2"),  # the L2 ablation's
                ("mtr_tiny", "ewta"): st("ewta"), ("wayformer_tiny", "awta"): st("awta"),
                ("mtr_tiny_nms", "wta_anchor"): st("wta", queries=64)}
    table = {k: [row, {**row, "minFDE6": 5.0}] for k in settings}
    lines = study_wta._fewer_hypotheses(table, settings, tmp_path).splitlines()
    assert [line.split(" | ")[:3] for line in lines[2:]] == [
        ["| mtr_tiny", "awta", "6"], ["| mtr_tiny", "wta", "6"], ["| mtr_tiny_nms", "wta_anchor", "64"]]
    assert "| 2 | 1.00 ± 0.00 | 4.00 ± 1.41 | 0.400 ± 0.000 | 9.00 ± 0.00 | 3.50 ± 0.00 |" in lines[-1]
    assert lines[0].split(" | ")[7] == "minFDE6 of misses"
    assert (tmp_path / "fewer_hypotheses.md").read_text() == "\n".join(lines) + "\n"


def test_the_sensitivity_table_sets_each_schedule_against_wta_on_its_own_seeds():
    st = {"schedule": "exp", "T0": 2.0, "rho": 0.7, "epochs": 30}
    table = {("m", "wta"): [{"seed": s, "minFDE6": f, "MR": 0.5, "eff_hyp": 5.0} for s, f in [(0, 4.0), (1, 6.0), (2, 11.0)]],
             ("m", "awta_T2_rho0.7"): [{"seed": 1, "minFDE6": 3.0, "MR": 0.4, "eff_hyp": 6.0}],
             ("n", "awta_T2_rho0.7"): [{"seed": 0, "minFDE6": 3.0, "MR": 0.4, "eff_hyp": 6.0}]}
    settings = {k: st for k in table}
    rows = study_wta.sensitivity_rows(table, settings, [("m", "awta_T2_rho0.7"), ("n", "awta_T2_rho0.7")])[2:]
    # seed 1 only: WTA's 6.0 m of that seed, not its 3-seed mean of 7.0, and the ratio 3 / 6
    assert rows[0].endswith("| 1 | 3.00 | 0.400 | 6.00 | 6.00 | 0.500 |")
    assert rows[1].endswith("| - | - |")  # model n has no WTA run to pair with
    assert rows[2].startswith("| m | wta | WTA (reference) |") and "| 3 | 7.00 ± 3.61 |" in rows[2]


def test_plan_steps_parse_and_end_with_the_report(capsys):
    """The run list prints each step as its command line and ends with the report."""
    assert plan.main(["--dry-run"]) == 0
    assert plan.PLAN[-1] == ("wta", ["report"])
    printed = capsys.readouterr().out.splitlines()
    assert printed[0] == "python -m studies.wta run" and len(printed) == len(plan.PLAN)


def test_report_of_runs_without_an_evaluation_names_what_is_missing(monkeypatch, tmp_path, capsys):
    """A run from before eval.npz (metrics, history, resolved config only) with no local checkpoint cannot be
    evaluated: the report says so instead of failing."""
    run = tmp_path / "wayformer_tiny__wta__s0"
    run.mkdir()
    (run / "metrics.json").write_text(json.dumps({"epoch": 2, "minFDE6": 1.0}))
    (run / "resolved_config.yaml").write_text("trainer:\n  max_epochs: 3\n")
    (run / "history.csv").write_text("epoch,val/minFDE6\n0,1.0\n")
    monkeypatch.setattr(study_wta, "RESULTS", tmp_path)
    assert study_wta.main(["report", "--out", str(tmp_path / "out"), "--benchmarks", ""]) == 1
    assert "none with eval.npz or a local checkpoint" in capsys.readouterr().out


def test_study_trains_the_tiny_models_at_their_budgets_lr_and_the_overrides_compose():
    """The study's Wayformer-tiny runs carry max_lr=1e-3 and its MTR-tiny runs lr=1e-3 (the 10-epoch
    defaults' 5e-3 stalls / diverges at 30 x 426 steps, docs/method.md §7.10); the overrides reach the
    composed optimiser and schedule."""
    args = _args()
    way = study_wta.model_overrides("wayformer_tiny", args)
    assert "model.scheduler.max_lr=1e-3" in way
    assert not any("max_lr" in o for o in study_wta.model_overrides("mlp_reference", args))
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(study_wta.ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", ["model=wayformer_tiny", *way])
    assert cfg.model.scheduler.max_lr == 1e-3 and cfg.model.scheduler._target_.endswith("OneCycleLR")
    for mtr in ("mtr_tiny", "mtr_tiny_nms"):
        over = list(study_wta.MODEL_SETTINGS[mtr])  # model_overrides would also make the intention points
        with initialize_config_dir(str(study_wta.ROOT / "conf"), version_base="1.3"):
            assert compose("train", [f"model={mtr}", *over]).model.optimizer.lr == 1e-3


def test_the_late_lr_step_moves_mtr_tinys_halvings_after_awtas_split():
    """The plan's MTR-tiny pair with the late decay: its override composes (Hydra takes the quoted
    interpolation) and puts the halvings at 70-95 % of the run, after the official schedule's T = 0.4 m."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from unitraj_awta.config_resolvers import register_resolvers

    step = next(argv for module, argv in plan.PLAN if "--tag" in argv and "_late_lr" in argv)
    assert step[step.index("--set") + 1] == plan.LATE_LR and {"wta", "awta"} <= set(step)
    register_resolvers()
    milestones = {}
    for over in ([], [plan.LATE_LR]):
        with initialize_config_dir(str(study_wta.ROOT / "conf"), version_base="1.3"):
            cfg = compose("train", ["model=mtr_tiny", "loss=awta", "trainer.max_epochs=30", *over])
        milestones[bool(over)] = OmegaConf.to_container(cfg.model.scheduler, resolve=True)["milestones"]
    assert milestones == {False: [12, 18, 24, 27], True: [21, 24, 27, 28]}
    # the official aWTA schedule (conf/loss/awta.yaml) is below 0.4 m, where MTR-tiny's split ended, by
    # epoch 18, before the first late halving; the default decay halves at epoch 12, inside the split
    assert cfg.loss.T0 * cfg.loss.rho ** 18 < 0.4 < cfg.loss.T0 * cfg.loss.rho ** milestones[False][0]
    assert 18 < milestones[True][0]


def _committed_run(run, loss: str, split: str, minfde, labels):
    """The files git keeps of a finished study run, trained in another checkout (its split paths do
    not exist here): resolved_config.yaml, metrics.json, history.csv and eval.npz."""
    import numpy as np
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from unitraj_awta.config_resolvers import register_resolvers

    register_resolvers()
    with initialize_config_dir(config_dir=str(study_wta.ROOT / "conf"), version_base=None):
        cfg = compose("train", overrides=["model=wayformer_tiny", f"loss={loss}", "data=synthetic",
                                          "trainer.max_epochs=2", "paths.data_dir=/elsewhere/data/study",
                                          "data.synthetic.train_scenes=3", "data.synthetic.val_scenes=2"])
    # what train.py writes: the resolved run config (these sections are all the report reads)
    cfg = OmegaConf.create({k: OmegaConf.to_container(cfg[k], resolve=True) for k in ("data", "loss", "model", "trainer")})
    cfg.data.train_dir, cfg.data.val_dir = f"/elsewhere/data/study/{split}/train", f"/elsewhere/data/study/{split}/val"
    run.mkdir(parents=True)
    OmegaConf.save(cfg, run / "resolved_config.yaml")
    (run / "metrics.json").write_text(json.dumps({"epoch": 1, "minFDE6": float(np.mean(minfde))}))
    (run / "history.csv").write_text("epoch,minADE6,minFDE6,eff_hyp,temperature\n0,3.0,9.0,1.0,10.0\n1,2.0,5.0,4.5,8.34\n")
    n = len(minfde)
    write_npz_atomic(
        run / study_wta.EVAL_FILE, compressed=True, minFDE=np.array(minfde, np.float32), minADE=np.ones(n, np.float32),
        miss=np.array([f > 2 for f in minfde], np.float32), brier=np.array(minfde, np.float32) + 0.5,
        winner=np.arange(n, dtype=np.int8) % 6, cover=np.ones(n, np.float32), label=np.array(labels, np.int8),
        index=np.arange(n, dtype=np.int32), cv_fde=np.full(n, 20.0, np.float32), shown=np.arange(2, dtype=np.int32),
        shown_trajs=np.zeros((2, 6, 60, 2), np.float32), shown_probs=np.full((2, 6), 1 / 6, np.float32))


def test_report_is_rebuilt_from_the_committed_files_alone(monkeypatch, tmp_path):
    """No checkpoint on this machine, split paths of another checkout: eval.npz beside the other files
    is enough, and the validation split is remade here (under DATA) for the reference rows and plots."""
    monkeypatch.setattr(study_wta, "RESULTS", tmp_path / "results")
    monkeypatch.setattr(study_wta, "DATA", tmp_path / "data")
    split = "synthetic_s0_n3_2_test"
    _committed_run(study_wta.run_dir("wayformer_tiny", "wta", 0), "wta", split, [2.0, 4.0], [3, 0])
    _committed_run(study_wta.run_dir("wayformer_tiny", "awta", 0), "awta", split, [1.0, 1.5], [3, 0])
    out = tmp_path / "out"
    out.mkdir()
    (out / "wta_vs_awta_mtr_tiny.png").write_bytes(b"left by an earlier report")
    assert study_wta.main(["report", "--out", str(out), "--benchmarks", ""]) == 0
    assert (tmp_path / "data" / split / "val" / "manifest.json").is_file()
    table = (out / "table.md").read_text()
    wta_row = next(line for line in table.splitlines() if line.startswith("| wayformer_tiny | wta |"))
    assert "| 3.00 |" in wta_row and "| 0.500 |" in wta_row  # minFDE6 mean of 2 and 4, MR 1 of 2
    assert "| reference | oracle |" in table
    assert "Trained on (runs per CPU model" in table and "not recorded: 2" in table  # no machine.json here
    assert "| wayformer_tiny | awta | wta | 1 | 0.417 |" in table  # paired ratio 1.25 / 3.0
    assert (out / "wta_vs_awta_wayformer_tiny.png").is_file() and (out / "effective_hypotheses.png").is_file()
    assert not (out / "wta_vs_awta_mtr_tiny.png").exists()  # the stale figure of a model with no runs is gone


def test_an_evaluation_file_of_an_older_layout_or_older_than_the_checkpoint_is_not_read(tmp_path):
    import os

    import numpy as np

    run = tmp_path / "run"
    run.mkdir()
    np.savez(run / study_wta.EVAL_FILE, minFDE=np.ones(2))  # the old cache: no per-branch samples to draw
    assert study_wta.read_eval(run) is None
    _committed_run(tmp_path / "r2", "wta", "s", [2.0, 4.0], [3, 0])
    assert study_wta.read_eval(tmp_path / "r2")["minFDE"].tolist() == [2.0, 4.0]
    (tmp_path / "r2" / "checkpoints").mkdir()
    ckpt = tmp_path / "r2" / "checkpoints" / "last.ckpt"
    ckpt.write_bytes(b"")
    t = (tmp_path / "r2" / study_wta.EVAL_FILE).stat().st_mtime
    os.utime(ckpt, (t + 10, t + 10))  # the run trained on after its evaluation
    assert study_wta.read_eval(tmp_path / "r2") is None


def test_an_unfinished_run_without_its_checkpoint_starts_again_from_clean_files(monkeypatch, tmp_path):
    """A run stopped in another checkout (its partial files committed, its checkpoint not) trains again from
    epoch 0: its old history must not be continued by the new run."""
    monkeypatch.setattr(study_wta, "RESULTS", tmp_path)
    monkeypatch.setattr(study_wta.subprocess, "call", lambda cmd, **kw: 0)
    run = tmp_path / "wayformer_tiny__wta__s0"
    run.mkdir()
    (run / "metrics.json").write_text(json.dumps({"epoch": 3}))
    (run / "history.csv").write_text("epoch,minFDE6\n0,9.0\n")
    (run / "machine.json").write_text(json.dumps([{"cpu": "elsewhere", "resumed": False}]))
    args = SimpleNamespace(**_args().__dict__, parallel=1, tag="", set=[], schedule="exp", train_scenes=5, val_scenes=2)
    study_wta.launch("wayformer_tiny", "wta", 0, args)
    # train.py (mocked here) notes its own launch: the stale one must not stay in front of it
    assert not any((run / f).exists() for f in ("history.csv", "metrics.json", "machine.json"))


def test_committed_reports_name_split_folders_relative_to_the_repository(tmp_path):
    inside = study_wta.ROOT / "data" / "study" / "split" / "val"
    assert study_wta.repo_relative(str(inside)) == "data/study/split/val"
    assert study_wta.repo_relative(str(tmp_path / "val")) == str(tmp_path / "val")  # outside: left as given


def test_a_tagged_run_is_paired_with_the_wta_run_of_the_longest_tail_of_its_tag():
    table = {("m", k): [] for k in ("wta", "wta_late_lr", "wta_l2", "awta_T2_late_lr", "awta_T2_rho0.834",
                                    "awta_l2", "rwta", "awta_auto")}
    partner = {lo: study_wta.wta_partner(table, "m", lo) for m, lo in table if not lo.startswith("wta")}
    # the probe with the late decay is set against WTA with the same decay, not against plain WTA
    assert partner == {"awta_T2_late_lr": "wta_late_lr", "awta_T2_rho0.834": "wta", "awta_l2": "wta_l2",
                       "rwta": "wta", "awta_auto": "wta"}
    assert study_wta.wta_partner({}, "other", "awta_late_lr") == "wta"  # no tagged WTA run of that model


def _per_sample(fde, label):
    return {"minFDE": np.array(fde, np.float32), "label": np.array(label, np.int64),
            "index": np.arange(len(fde), dtype=np.int64)}


def test_the_gap_by_branch_adds_up_to_the_paired_gap_and_lands_on_the_branch_that_lost():
    from studies import branch_gap

    label = [0, 0, 0, 1, 1, 3]
    wta = _per_sample([1.0, 2.0, 1.0, 2.0, 3.0, 10.0], label)
    run = _per_sample([1.5, 2.0, 0.5, 8.0, 9.0, 10.0], label)  # straight level, right 12 m worse in all
    parts = branch_gap.gap_by_branch(run, wta)
    assert parts.shape == (4,)
    assert parts == pytest.approx([0.0, 2.0, 0.0, 0.0])
    assert parts.sum() == pytest.approx(run["minFDE"].mean() - wta["minFDE"].mean())
    shuffled = {**wta, "index": wta["index"][::-1].copy()}
    with pytest.raises(ValueError, match="different samples"):
        branch_gap.gap_by_branch(run, shuffled)
    with pytest.raises(ValueError, match="outside 0..3"):
        branch_gap.gap_by_branch(_per_sample([1.0], [4]), _per_sample([1.0], [4]))


def test_the_gap_table_pairs_the_seeds_both_runs_have():
    from studies import branch_gap

    label = [0, 1]
    evals = {("m", "wta", "s0"): _per_sample([1.0, 1.0], label), ("m", "wta", "s1"): _per_sample([1.0, 1.0], label),
             ("m", "awta", "s0"): _per_sample([1.0, 5.0], label), ("m", "awta", "s1"): _per_sample([3.0, 1.0], label),
             ("m", "awta", "s2"): _per_sample([99.0, 99.0], label)}  # no WTA seed 2: left out
    text = branch_gap.gap_table(evals, [("m", "awta"), ("m", "wta")], lambda m, lo: None if lo == "wta" else "wta")
    rows = text.splitlines()[2:]
    assert len(rows) == 1
    # seed 0: right +2.0 (gap 2.0); seed 1: straight +1.0 (gap 1.0)
    assert rows[0] == "| m | awta | wta | 2 | +1.50 ± 0.71 | +0.50 ± 0.71 | +1.00 ± 1.41 | +0.00 ± 0.00 | +0.00 ± 0.00 |"
