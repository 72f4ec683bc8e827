"""Training on cached scene-encoder tokens (train.token_cache_steps): the same loss, a frozen encoder, the cycle."""

from __future__ import annotations

import pytest
import torch
from test_train_data import TINY, tiny_run_config

from m2diffuser_ros.diffusion.model import DiffusionModel
from m2diffuser_ros.train import trainer
from m2diffuser_ros.train.config import TrainConfig
from m2diffuser_ros.train.token_cache import TokenCache, cached_loss


def _encoder(model):
    return {k: v.clone() for k, v in model.net.scene_encoder.state_dict().items()}


def _rest(model):
    return {k: v.clone() for k, v in model.state_dict().items() if not k.startswith("net.scene_encoder.")}


def test_cached_loss_equals_the_model_loss_on_fresh_tokens(tmp_path):
    t = trainer.Trainer(tiny_run_config(tmp_path), resume=False)
    cache = TokenCache(t.train_ds, batch_size=7)  # batches that do not divide the split
    cache.refresh(t.model)
    assert cache.tokens.shape == (len(t.train_ds), 16, TINY.model.d_model) and cache.refreshes == 1
    indices = [3, 0, 17, 9]
    batch = torch.utils.data.default_collate([t.train_ds[i] for i in indices])
    want = t.model.loss(batch, torch.Generator().manual_seed(5), noise_draws=3)
    got = cached_loss(t.model, *cache.batch(indices), torch.Generator().manual_seed(5), noise_draws=3)
    assert torch.allclose(got, want, rtol=1e-5, atol=1e-7), (got, want)


def test_a_stale_cache_is_refused():
    cache = TokenCache(torch.utils.data.TensorDataset(torch.zeros(4)))
    with pytest.raises(RuntimeError, match="stale"):
        cache.batch([0])
    with pytest.raises(ValueError, match="noise_draws"):
        cached_loss(DiffusionModel(TINY), torch.zeros(1, 16, 32), torch.zeros(1, 16, 3), torch.zeros(1, 16, 10), noise_draws=0)


def test_cycle_freezes_the_encoder_on_cached_steps_and_refreshes_after_ordinary_ones(tmp_path):
    cfg = tiny_run_config(tmp_path, max_steps=7, encoder_train_steps=2, token_cache_steps=3, lr=1e-3)
    t = trainer.Trainer(cfg, resume=False)
    assert [t.encoder_frozen_at(s) for s in range(7)] == [False, False, True, True, True, False, False]
    seen = []
    for _ in range(7):
        enc, rest = _encoder(t.model), _rest(t.model)
        t.cycle_step()
        moved_enc = any(not torch.equal(v, _encoder(t.model)[k]) for k, v in enc.items())
        moved_rest = any(not torch.equal(v, _rest(t.model)[k]) for k, v in rest.items())
        seen.append((moved_enc, moved_rest))
    assert seen == [(True, True)] * 2 + [(False, True)] * 3 + [(True, True)] * 2
    assert t.token_cache.refreshes == 1 and t.token_cache.stale and t.step_count == 7
    assert t.samples_seen == 7 * cfg.train.batch_size


def test_cached_steps_take_the_ordinary_data_order(tmp_path):
    cfg = tiny_run_config(tmp_path, max_steps=3, token_cache_steps=3)
    t = trainer.Trainer(cfg, resume=False)
    taken = []
    original = t.token_cache.batch
    t.token_cache.batch = lambda indices: (taken.append(list(indices)), original(indices))[1]
    for _ in range(3):
        t.cycle_step()
    order = iter(t.make_sampler(0))
    assert taken == [next(order) for _ in range(3)]


def test_run_with_the_token_cache_writes_its_checkpoints(tmp_path):
    result = trainer.train(tiny_run_config(tmp_path, max_steps=4, encoder_train_steps=1, token_cache_steps=2))
    assert result["steps"] == 4 and not result["stopped_early"]
    assert (tmp_path / "run" / "checkpoints" / "step_00000004").is_dir()


def test_token_cache_settings_are_checked():
    with pytest.raises(ValueError, match="token_cache_steps"):
        TrainConfig(encoder_train_steps=5)
    with pytest.raises(ValueError, match="token_cache_steps"):
        TrainConfig(token_cache_steps=-1)
