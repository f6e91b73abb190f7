"""One source of truth per setting (issue 15 item 3): every experiment and every model x data combination
resolves the sample sizes, feature sizes and optimisation it resolved when each file spelt them out, and
`python -m data_prep` reads the very sample presets training reads.

The expected values below are those of main before the presets, resolvers, base files and the nested
optimizer (99ef171): written out here once, so that a change to a shared file that moves any of them fails.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from data_prep.presets import preset_names, sample_config, sample_config_from_args
from unitraj_awta.data.samples import SampleConfig
from unitraj_awta.optim import OPTIM_KEYS, network_config

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"
MODELS = sorted(p.stem for p in (CONF / "model").glob("*.yaml"))
DATASETS = sorted(p.stem for p in (CONF / "data").glob("*.yaml") if p.stem != "cache")
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))

#: UniTraj's Wayformer sample; the other presets differ from it by the keys given
WAYFORMER_SAMPLE = {"past_len": 21, "future_len": 60, "current_frame": None, "max_agents": 32, "max_polylines": 384,
                    "max_points": 30, "point_spacing": 0.5, "map_range": 100.0, "center_offset": [30.0, 0.0],
                    "object_types": ["VEHICLE"], "agent_filter": "unitraj", "min_valid_ratio": 0.5,
                    "min_vehicle_motion": 2.0, "map_selection": "box", "break_distance": 1.0}
PRESET_CHANGES = {"wayformer": {},
                  "mtr": {"max_agents": 64, "max_polylines": 768, "max_points": 20, "map_selection": "split"},
                  "synthetic": {"max_polylines": 64, "max_points": 6, "point_spacing": 2.5, "map_selection": "resample"}}
#: each dataset's preset and window
DATASET_SAMPLE = {"av2": ("wayformer", 20), "womd": ("wayformer", 20), "scenarionet": ("wayformer", 20),
                  "synthetic": ("synthetic", None)}

ADAMW = "torch.optim.AdamW"
WAYFORMER_OPTIM = {"optimizer": {"_target_": ADAMW, "lr": 2e-4, "eps": 1e-4, "weight_decay": 0.01},
                   "scheduler": {"_target_": "torch.optim.lr_scheduler.OneCycleLR", "max_lr": 2e-4,
                                 "total_steps": "max_epochs", "pct_start": 0.02, "div_factor": 100,
                                 "final_div_factor": 10},
                   "scheduler_interval": "epoch", "gradient_clip_val": 5.0}
WAYFORMER_TINY_OPTIM = {**WAYFORMER_OPTIM, "scheduler": {**WAYFORMER_OPTIM["scheduler"], "max_lr": 5e-3}}
MTR_OPTIM = {"optimizer": {"_target_": ADAMW, "lr": 1e-4, "weight_decay": 0.01},
             "scheduler": {"_target_": "unitraj_awta.optim.step_decay", "milestones": [44, 48, 56, 58], "gamma": 0.5,
                           "min_lr": 1e-6},
             "scheduler_interval": "epoch", "gradient_clip_val": 1000.0}
MTR_TINY_OPTIM = {**MTR_OPTIM, "optimizer": {**MTR_OPTIM["optimizer"], "lr": 5e-3},
                  "scheduler": {**MTR_OPTIM["scheduler"], "milestones": [6, 9, 12, 14], "min_lr": 5e-5}}  # 15 epochs
#: per model: optimizer, scheduler ("max_epochs": the trainer's), interval and clip, `_partial_` left out
OPTIM = {"mlp_reference": {"optimizer": {"_target_": ADAMW, "lr": 1e-3, "weight_decay": 0.0},
                           "scheduler": {"_target_": "torch.optim.lr_scheduler.CosineAnnealingLR",
                                         "T_max": "max_epochs"},
                           "scheduler_interval": "epoch", "gradient_clip_val": 5.0},
         "mtr": MTR_OPTIM, "mtr_nms": MTR_OPTIM, "mtr_tiny": MTR_TINY_OPTIM, "mtr_tiny_nms": MTR_TINY_OPTIM,
         "wayformer": WAYFORMER_OPTIM, "wayformer_polyline": WAYFORMER_OPTIM,
         "wayformer_tiny": WAYFORMER_TINY_OPTIM, "wayformer_polyline_tiny": WAYFORMER_TINY_OPTIM}


def expected_sample(preset: str, current_frame: int | None) -> dict:
    return {**WAYFORMER_SAMPLE, **PRESET_CHANGES[preset], "current_frame": current_frame}


def expected_optim(model: str, max_epochs: int) -> dict:
    def fill(node):
        return {k: (max_epochs if v == "max_epochs" else v) for k, v in node.items()}

    return {k: fill(v) if isinstance(v, dict) else v for k, v in OPTIM[model].items()}


def composed(*overrides: str):
    with initialize_config_dir(str(CONF), version_base="1.3"):
        cfg = compose("train", [*overrides, "run_dir=/tmp/unused", "run_name=x"], return_hydra_config=True)
    choices = dict(cfg.hydra.runtime.choices)
    return {k: OmegaConf.to_container(v, resolve=True) if OmegaConf.is_config(v) else v
            for k, v in cfg.items() if k != "hydra"}, choices


def optim_of(model_cfg: dict) -> dict:
    """The optimisation keys of a resolved model config, without Hydra's `_partial_` flags."""
    out = {k: model_cfg[k] for k in OPTIM_KEYS}
    for k in ("optimizer", "scheduler"):
        assert out[k].pop("_partial_") is True  # called with the parameters / the optimizer by the module
    return out


def test_every_group_option_is_covered():
    assert set(OPTIM) == set(MODELS) and set(DATASET_SAMPLE) == set(DATASETS)
    assert set(preset_names()) == set(PRESET_CHANGES)


@pytest.mark.parametrize("data", DATASETS)
@pytest.mark.parametrize("model", MODELS)
def test_model_x_data_resolves_the_values_of_before(model, data):
    cfg, _ = composed(f"model={model}", f"data={data}")
    assert cfg["data"]["sample"] == expected_sample(*DATASET_SAMPLE[data])
    assert (cfg["data"]["agent_feat_dim"], cfg["data"]["map_feat_dim"]) == (39, 29)
    assert (cfg["data"]["past_len"], cfg["data"]["future_len"]) == (21, 60)
    assert cfg["model"]["agent_feat_dim"] == 39 and cfg["model"].get("map_feat_dim", 29) == 29
    assert optim_of(cfg["model"]) == expected_optim(model, cfg["trainer"]["max_epochs"])
    assert cfg["trainer"]["gradient_clip_val"] == OPTIM[model]["gradient_clip_val"]
    assert cfg["trainer"]["max_epochs"] == 15  # trainer=cpu
    assert not set(network_config(cfg["model"])) & set(OPTIM_KEYS)
    if data != "synthetic":
        assert cfg["data"]["train_dir"] == f"data/{data}/train" and cfg["data"]["val_dir"] == f"data/{data}/val"


@pytest.mark.parametrize("trainer, max_epochs", [("gpu", 150), ("ddp", 150), ("debug", 1)])
def test_schedules_follow_the_trainer(trainer, max_epochs):
    for model in ("wayformer", "mlp_reference", "mtr"):
        cfg, _ = composed(f"model={model}", f"trainer={trainer}")
        assert optim_of(cfg["model"]) == expected_optim(model, max_epochs)
        assert cfg["trainer"]["gradient_clip_val"] == OPTIM[model]["gradient_clip_val"]


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_experiment_resolves_the_values_of_before(name):
    cfg, choices = composed(f"experiment={name}")
    family, dataset = name.split("_")[:2]
    model = "mtr_nms" if name.endswith("_nms") else family
    assert (choices["data"], choices["data/sample"], choices["model"]) == (dataset, family, model)
    assert choices["model/optim"] == family
    assert cfg["data"]["sample"] == expected_sample(family, 20)
    assert (cfg["data"]["agent_feat_dim"], cfg["data"]["map_feat_dim"]) == (39, 29)
    assert cfg["model"]["agent_feat_dim"] == 39 and cfg["model"]["map_feat_dim"] == 29
    assert optim_of(cfg["model"]) == expected_optim(model, 150)
    assert cfg["trainer"]["gradient_clip_val"] == OPTIM[model]["gradient_clip_val"]
    assert (cfg["data"]["batch_size"], cfg["data"]["val_batch_size"]) == ((32, 64) if family == "mtr" else (16, 64))
    assert (cfg["seed"], cfg["trainer"]["max_epochs"], cfg["trainer"]["devices"]) == (42, 150, 8)
    assert cfg["callbacks"]["best_checkpoint"]["save_top_k"] == 5
    assert cfg["data"]["train_dir"] == f"data/{dataset}/train"


def test_mtr_nms_is_mtr_with_64_queries_and_nms():
    mtr, _ = composed("model=mtr")
    nms, _ = composed("model=mtr_nms")
    differ = {k for k in mtr["model"] if mtr["model"][k] != nms["model"].get(k)}
    assert differ == {"intention_points", "num_queries", "nms"} and set(nms["model"]) == set(mtr["model"])
    assert (nms["model"]["num_queries"], nms["model"]["nms"], nms["model"]["intention_points"]) == (64, True, None)


def test_feature_sizes_are_derived_from_the_sample():
    cfg, _ = composed("model=mtr_tiny", "data=av2", "data.sample.past_len=11")
    assert cfg["data"]["agent_feat_dim"] == cfg["model"]["agent_feat_dim"] == 18 + 11
    assert cfg["model"]["past_len"] == 11
    # nobody writes a feature size by hand: the data base derives them, the models and experiments read them
    for path in CONF.rglob("*.yaml"):
        for line in path.read_text().splitlines():
            m = re.match(r"\s*(agent_feat_dim|map_feat_dim):\s*(\S+)", line)
            if m:
                assert m.group(2).startswith("${"), f"{path.relative_to(REPO)}: {line.strip()}"


def test_sample_keys_are_written_once():
    """Each sample key is set in conf/data/sample/ only, except the window (current_frame) of each dataset."""
    for path in CONF.rglob("*.yaml"):
        if path.parent.name == "sample":
            continue
        text = OmegaConf.load(path)
        sample = (text.get("data") or {}).get("sample") if "data" in text else text.get("sample")
        assert set(sample or {}) <= {"current_frame"}, f"{path.relative_to(REPO)} sets data.sample keys"


@pytest.mark.parametrize("source", ["av2", "womd", "scenarionet", "synthetic"])
@pytest.mark.parametrize("preset", ["wayformer", "mtr", "synthetic"])
def test_preprocessing_reads_the_presets_training_reads(source, preset):
    cfg, _ = composed(f"data={source}", f"data/sample={preset}")
    assert sample_config(preset, source=source) == SampleConfig.from_dict(cfg["data"]["sample"])
    assert sample_config(preset, source=source).to_dict() == expected_sample(preset, DATASET_SAMPLE[source][1])


def test_cli_sample_config_as_before():
    """`--preset` wayformer / mtr on real data: UniTraj's window (20); on synthetic scenes their own (None);
    then --current-frame, then --set in Hydra's syntax."""
    def cli(source, preset="wayformer", current_frame=None, *settings):
        return sample_config_from_args(argparse.Namespace(source=source, preset=preset, current_frame=current_frame,
                                                          set=list(settings)))

    assert cli("av2") == SampleConfig(current_frame=20)
    assert cli("synthetic") == SampleConfig()
    assert cli("womd", "mtr") == SampleConfig(current_frame=20, max_agents=64, max_polylines=768, max_points=20,
                                              map_selection="split")
    assert cli("av2", "wayformer", 49).current_frame == 49
    got = cli("scenarionet", "wayformer", 49, "current_frame=null", "max_agents=16", "center_offset=[10,0]",
              "object_types=[VEHICLE,CYCLIST]", "point_spacing=1")
    assert got == SampleConfig(current_frame=None, max_agents=16, center_offset=(10.0, 0.0),
                               object_types=("VEHICLE", "CYCLIST"), point_spacing=1.0)
    assert isinstance(got.point_spacing, float) and isinstance(got.max_agents, int)
    for bad, message in [("max_agent=3", r"--set 'max_agent=3': expected KEY=VALUE with KEY in"),
                         ("max_agents=abc", r"sample config key max_agents='abc': must be int"),
                         ("object_types=TRUCK", r"object_types='TRUCK': must be tuple\[str, \.\.\.\]"),
                         ("center_offset=1,2", r"Ambiguous value")]:
        with pytest.raises(ValueError, match=message):
            cli("av2", "wayformer", None, bad)
    with pytest.raises(ValueError, match="Could not find 'data/sample/nope'"):
        cli("av2", "nope")
