"""Issue 14, training guards: a non-finite loss or gradient stops the run naming the step and the
samples, with no checkpoint of NaN weights (D3); values that cannot train are refused naming the
key (D4 clip, D10 loss weights, D19 num_modes, D20 max_epochs, D9 data.sample); empty caches are an
error naming the folder (D8); resuming a finished run says so (D21)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch

from data_prep.pipeline import run_pipeline
from data_prep.presets import sample_config
from data_prep.source import Failure, SceneSource
from data_prep.synthetic import SyntheticSource
from tests.helpers.train_runs import compose_train, train_tiny
from unitraj_awta.config_checks import ConfigError
from unitraj_awta.data.cache import CacheError, CacheReader
from unitraj_awta.data.cache_columns import read_column, rewrite_column
from unitraj_awta.guards import NonFiniteError, NonFiniteGuard


@pytest.fixture(scope="module")
def caches(tmp_path_factory):
    """(train, val, empty) caches built with the default sample config of conf/data/synthetic.yaml."""
    tmp = tmp_path_factory.mktemp("caches")

    class Nothing(SceneSource):
        name = "nothing"

        def work_items(self):
            return ["0"]

        def read(self, item):
            yield Failure("nothing", item, "no scene here")

    # the sample train.py asks of data=synthetic (conf/data/sample/synthetic.yaml); SampleConfig() is UniTraj's
    sample = sample_config("synthetic", source="synthetic")
    run_pipeline(SyntheticSource(16, seed=0), tmp / "train", sample, progress=False)
    run_pipeline(SyntheticSource(8, seed=1), tmp / "val", sample, progress=False)
    run_pipeline(Nothing(), tmp / "empty", sample, progress=False)
    return tmp / "train", tmp / "val", tmp / "empty"


def _on(train_dir, val_dir) -> list[str]:
    return ["data.synthetic=null", "data.split_name=given", f"data.train_dir={train_dir}", f"data.val_dir={val_dir}"]


# --------------------------------------------------------------------------------------- D3

def test_d3_non_finite_loss_stops_training_naming_step_and_samples(tmp_path, caches):
    train_dir, val_dir, _ = caches
    poisoned = tmp_path / "poisoned"
    import shutil

    shutil.copytree(train_dir, poisoned)
    future = read_column(poisoned / "shard_00000", "agent_future")
    future[0, 5, 0] = 1e30  # sample 0's own future: finite, absurd
    rewrite_column(poisoned / "shard_00000", "agent_future", future)
    first = CacheReader(poisoned)[0]
    with pytest.raises(NonFiniteError, match=r"non-finite loss \(\w+\) at step \d+ \(epoch 0, batch 0\)") as e:
        # loss=awta (fixed T0): with the default T0=auto the absurd future makes the measured T0 overflow
        # and the cooling rate 0, which stops the run first with a ValueError (issue 13 report)
        train_tiny(tmp_path, *_on(poisoned, val_dir), "data.shuffle=false", "loss=awta")
    assert f"{first.scenario_id}/{first.track_id} (#0)" in str(e.value)
    run = tmp_path / "run"
    assert not list((run / "checkpoints").glob("*.ckpt"))  # no checkpoint at all, NaN or not
    assert not (run / "metrics.json").exists()


def test_d3_non_finite_gradient_is_caught_before_the_optimizer_step():
    guard = NonFiniteGuard()
    module = torch.nn.Linear(2, 1)
    module.weight.grad = torch.tensor([[float("nan"), 0.0]])
    module.bias.grad = torch.zeros(1)
    batch = SimpleNamespace(scenario_id=["s1", "s2"], track_id=["7", "8"], sample_index=torch.tensor([4, 9]))
    guard.on_train_batch_start(SimpleNamespace(global_step=12, current_epoch=3), module, batch, 5)
    with pytest.raises(NonFiniteError, match=r"non-finite gradient \(in 1 parameter\(s\), first \['weight'\]\) "
                                             r"at step 12 \(epoch 3, batch 5\).*s1/7 \(#4\), s2/8 \(#9\)"):
        guard.on_before_optimizer_step(None, module, None)
    module.weight.grad = torch.zeros(1, 2)
    guard.on_before_optimizer_step(None, module, None)  # finite: no error


def test_d3_guard_is_in_the_training_config(tmp_path):
    cfg = compose_train(tmp_path)
    assert cfg.callbacks.nonfinite_guard._target_ == "unitraj_awta.guards.NonFiniteGuard"


# ------------------------------------------------------------------------ D4 D10 D19 D20 D9

@pytest.mark.parametrize("override, message", [
    ("model.gradient_clip_val=-1", r"model.gradient_clip_val=-1(\.0)?: must be a finite number >= 0; to disable "
                                   r"clipping set model.gradient_clip_val=0"),
    ("loss.reg_weight=-1", r"loss.reg_weight=-1(\.0)?: a loss weight must be a finite number >= 0"),
    ("loss.cls_weight=-0.5", r"loss.cls_weight=-0.5: a loss weight"),
    ("model.num_modes=0", r"model.num_modes=0: must be an integer >= 1"),
    ("module.num_modes=0", r"module.num_modes=0: must be an integer >= 1"),
    ("trainer.max_epochs=0", r"trainer.max_epochs=0: must be an integer >= 1"),
    ("data.sample.max_agents=0", r"data.sample.max_agents=0: must be an integer >= 1"),
    ("data.sample.max_points=-3", r"data.sample.max_points=-3: must be an integer >= 2"),
])
def test_config_values_that_cannot_train_are_refused_naming_the_key(tmp_path, override, message):
    with pytest.raises(ConfigError, match=message):
        train_tiny(tmp_path, override)
    assert not (tmp_path / "data").exists()  # refused before any data was generated


def test_d10_module_refuses_negative_weights_without_train_py(tmp_path):
    from unitraj_awta.module import ForecastModule

    cfg = compose_train(tmp_path, "loss.dense_weight=-2")
    with pytest.raises(ConfigError, match="loss.dense_weight=-2"):
        ForecastModule.from_config(cfg)


# --------------------------------------------------------------------------------------- D8

def test_d8_empty_training_cache_is_named(tmp_path, caches):
    _, val_dir, empty = caches
    with pytest.raises(CacheError, match=f"data.train_dir={empty}: the cache holds no samples .*no scene here"):
        train_tiny(tmp_path, *_on(empty, val_dir))


def test_d8_empty_validation_cache_is_named(tmp_path, caches):
    train_dir, _, empty = caches
    with pytest.raises(CacheError, match=f"data.val_dir={empty}: the cache holds no samples"):
        train_tiny(tmp_path, *_on(train_dir, empty))


@pytest.mark.slow  # among the longest of the suite (--durations); CI runs it
def test_d8_and_d21_on_a_finished_run(tmp_path, caches):
    """One finished tiny run: evaluate.py on an empty cache is an error naming it (D8); resuming the
    finished run says there is nothing to train (D21)."""
    from hydra import compose, initialize_config_dir

    import evaluate
    from tests.helpers.real_data_copies import REPO

    train_dir, val_dir, empty = caches
    run = train_tiny(tmp_path, *_on(train_dir, val_dir))
    last = run / "checkpoints" / "last.ckpt"
    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        cfg = compose("evaluate", [f"ckpt_path={last}", f"output={tmp_path / 'eval.json'}",
                                   f"data.val_dir={empty}", "trainer.enable_progress_bar=false"])
    with pytest.raises(CacheError, match=f"data.val_dir={empty}: the cache holds no samples"):
        evaluate.evaluate(cfg)
    assert not (tmp_path / "eval.json").exists()
    with pytest.raises(ConfigError, match=r"that run already finished \(1 epoch\(s\).*trainer.max_epochs=1.*"
                                          r"no new metrics.json.*evaluate.py ckpt_path="):
        train_tiny(tmp_path, *_on(train_dir, val_dir), f"ckpt_path={last}", run="resumed")
    assert not (tmp_path / "resumed").exists()
