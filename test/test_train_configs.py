"""The shipped config files load, validate, and agree with the code's presets."""

import pytest

from m2diffuser_ros.config import load_config
from m2diffuser_ros.diffusion.config import DiffusionConfig, ModelConfig, NormalizationConfig, cpu_preset, gpu_preset
from m2diffuser_ros.resources import config_dir
from m2diffuser_ros.train.config import TrainConfig, load_run_config


def test_model_yaml_files_match_presets():
    assert load_config(ModelConfig, config_dir() / "model_default.yaml", section="model") == cpu_preset()
    assert load_config(ModelConfig, config_dir() / "model_gpu.yaml", section="model") == gpu_preset()


@pytest.mark.parametrize("name", ["train_cpu.yaml", "train_default.yaml", "train_gpu.yaml"])
def test_train_yaml_files_load(name):
    cfg = load_run_config(config_dir() / name)
    paper = name == "train_default.yaml"  # the paper's schedule and optimiser settings
    assert cfg.diffusion == (DiffusionConfig() if paper else DiffusionConfig(beta_schedule="cosine"))
    limits = NormalizationConfig()  # the URDF's; the yaml narrows base x/y to the +-3.5 m of the data
    assert cfg.normalization.lower[:2] == (-3.5, -3.5) and cfg.normalization.upper[:2] == (3.5, 3.5)
    assert cfg.normalization.lower[2:] == limits.lower[2:] and cfg.normalization.upper[2:] == limits.upper[2:]
    assert cfg.train.lr == (3e-4 if name == "train_cpu.yaml" else 1e-4) and cfg.tasks == ("goal", "grasp", "place")
    assert cfg.model == (gpu_preset() if name == "train_gpu.yaml" else cpu_preset())


def test_typos_are_refused(tmp_path):
    bad = tmp_path / "t.yaml"
    bad.write_text("train: {learning_rate: 0.1}\n")
    with pytest.raises(ValueError, match="learning_rate"):
        load_run_config(bad)
    with pytest.raises(ValueError, match="batch_size"):
        TrainConfig(batch_size=0)


def test_the_shipped_recipe_and_its_experiments_load():
    cpu = load_run_config(config_dir() / "train_cpu.yaml")
    assert cpu.diffusion.beta_schedule == "cosine" and cpu.model == cpu_preset()
    assert cpu.train.state_dir == "models/training/m2diffuser_cpu" and cpu.train.noise_draws == 4
    linear = load_run_config(config_dir() / "experiments" / "linear_small.yaml")
    large = load_run_config(config_dir() / "experiments" / "cosine_large.yaml")
    assert linear.diffusion == DiffusionConfig() and linear.model == cpu.model and linear.train.state_dir == ""
    assert large.model.d_model == 256 and large.diffusion == cpu.diffusion
    assert (linear.train.lr, linear.train.batch_size, large.data) == (cpu.train.lr, cpu.train.batch_size, cpu.data)


def test_base_files_merge_section_by_section_and_cycles_are_refused(tmp_path):
    (tmp_path / "a.yaml").write_text("train: {lr: 0.002, batch_size: 8}\ndiffusion: {beta_schedule: cosine}\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\ntrain: {batch_size: 4}\n")
    cfg = load_run_config(tmp_path / "b.yaml")
    assert (cfg.train.lr, cfg.train.batch_size, cfg.diffusion.beta_schedule) == (0.002, 4, "cosine")
    (tmp_path / "a.yaml").write_text("base: b.yaml\n")
    with pytest.raises(ValueError, match="cycle"):
        load_run_config(tmp_path / "b.yaml")


def test_the_long_run_continues_the_shipped_state_to_70_epochs():
    import types

    from m2diffuser_ros.train.trainer import Trainer

    cpu = load_run_config(config_dir() / "train_cpu.yaml")
    long = load_run_config(config_dir() / "train_cpu_long.yaml")
    assert (long.model_config, long.data, long.train.state_dir) == (cpu.model_config, cpu.data, cpu.train.state_dir)
    assert (long.train.batch_size, long.train.noise_draws, long.train.seed) == (cpu.train.batch_size, cpu.train.noise_draws, cpu.train.seed)
    train_samples = 27_558  # 29,008 less the 5 % held out
    assert long.train.max_steps * long.train.batch_size / train_samples >= 70
    # resumed from the 12,000-step state (no Adam moments: warmup_from = 12,000), past train_cpu.yaml's decay:
    # the new config's schedule alone, after the warm-up
    resumed = types.SimpleNamespace(tc=long.train, warmup_from=12_000)
    lr = [Trainer.learning_rate(resumed, s) for s in (12_001, 12_100, 12_200, 50_000, 100_000, 121_000)]
    assert lr[0] == 3e-4 / 200 and lr[1] == 3e-4 / 2 and lr[2] == lr[3] == lr[4] == 3e-4
    assert abs(lr[5] - 3e-5) < 1e-12
    assert Trainer.learning_rate(resumed, 110_500) < 3e-4
