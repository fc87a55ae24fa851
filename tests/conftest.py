import pytest
import torch

from chapter_trl.config import load_config


@pytest.fixture
def dqn_cfg(tmp_path):
    """The DQN recipe's config with test-friendly logging; call with extra overrides."""

    def make(*overrides):
        return load_config(
            "dqn",
            [
                f"run_dir={tmp_path / 'run'}",
                "logger.wandb.mode=disabled",
                "logger.progress=false",
                *overrides,
            ],
        )

    return make


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)
