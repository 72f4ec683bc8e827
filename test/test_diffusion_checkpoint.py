"""Checkpoint save -> load round trip and refusal of configs that do not match."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
import yaml
from test_train_data import TINY, SyntheticTrajectories
from torch.utils.data import default_collate

from m2diffuser_ros.diffusion import (
    CheckpointMismatchError,
    DiffusionModel,
    load_checkpoint,
    read_metadata,
    save_checkpoint,
)


@pytest.fixture()
def saved(tmp_path):
    torch.manual_seed(0)
    model = DiffusionModel(TINY).eval()
    path = save_checkpoint(tmp_path / "ckpt", model, {"steps": 3, "dataset_hash": "sha256:x"})
    return model, path


def test_save_load_gives_identical_outputs(saved):
    model, path = saved
    loaded = load_checkpoint(path)
    batch = default_collate([SyntheticTrajectories(2)[i] for i in range(2)])
    s1 = model.encode_scene(batch["points"], batch["segments"])
    s2 = loaded.encode_scene(batch["points"], batch["segments"])
    a = model.sample(s1, batch["trajectory"][:, 0], 2, generator=torch.Generator().manual_seed(0))
    b = loaded.sample(s2, batch["trajectory"][:, 0], 2, generator=torch.Generator().manual_seed(0))
    assert torch.equal(a, b)
    assert loaded.config == model.config
    assert read_metadata(path)["steps"] == 3


def _edit(path, fn):
    data = yaml.safe_load((path / "config.yaml").read_text())
    fn(data)
    (path / "config.yaml").write_text(yaml.safe_dump(data))


def test_changed_config_is_refused_naming_the_key(saved):
    _, path = saved
    _edit(path, lambda d: d["model"].update(d_model=64))
    with pytest.raises(CheckpointMismatchError, match=r"model\.d_model") as err:
        load_checkpoint(path)
    assert any("model.d_model" in k for k in err.value.keys)


def test_unknown_and_missing_keys_are_refused(saved):
    _, path = saved
    _edit(path, lambda d: d["diffusion"].update(new_option=1))
    with pytest.raises(CheckpointMismatchError, match=r"unknown.*diffusion\.new_option"):
        load_checkpoint(path)
    _edit(path, lambda d: (d["diffusion"].pop("new_option"), d["normalization"].pop("lower")))
    with pytest.raises(CheckpointMismatchError, match=r"missing.*normalization\.lower"):
        load_checkpoint(path)


def test_expected_config_mismatch_and_wrong_weights_are_refused(saved, tmp_path):
    model, path = saved
    other = dataclasses.replace(TINY, diffusion=dataclasses.replace(TINY.diffusion, num_steps=100))
    with pytest.raises(CheckpointMismatchError, match=r"diffusion\.num_steps"):
        load_checkpoint(path, expect=other)
    # weights of a different network under a consistent config: caught by the weight check
    bigger = dataclasses.replace(TINY, model=dataclasses.replace(TINY.model, d_model=64))
    p2 = save_checkpoint(tmp_path / "big", DiffusionModel(bigger))
    cfg_text = (path / "config.yaml").read_text()
    (p2 / "config.yaml").write_text(cfg_text)
    from safetensors.torch import load_file, save_file
    save_file(load_file(str(p2 / "model.safetensors")), str(p2 / "model.safetensors"),
              metadata={"config": json.dumps(yaml.safe_load(cfg_text))})
    with pytest.raises(CheckpointMismatchError, match="weights do not fit"):
        load_checkpoint(p2)
