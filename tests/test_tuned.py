"""Per-task tuned hyperparameters (chapter_trl/tuned/<recipe>/<task>.yaml): picked by
``tuned=auto``, under the command line, off with ``tuned=none``."""

import pytest
from omegaconf import OmegaConf

from chapter_trl.config import TUNED_DIR, ConfigError, load_config
from chapter_trl.identity import flatten


def tuned_values(recipe, task):
    values = OmegaConf.to_container(OmegaConf.load(TUNED_DIR / recipe / f"{task}.yaml"))
    if "same_as" in values:  # a file that says another task's values are its own
        return tuned_values(recipe, values["same_as"])
    return flatten(values)


def value(cfg, key):
    return OmegaConf.select(cfg, key)


@pytest.mark.parametrize(
    "recipe,task,file",
    [
        ("ddpg", "FetchReach-v4", "FetchReach-v4"),
        ("ddpg", "MountainCarContinuous-v0-goal", "MountainCarContinuous-v0"),
        ("dqn", "MountainCar-v0", "MountainCar-v0"),
        ("dqn", "MountainCar-v0-goal", "MountainCar-v0"),  # a goal task shares its base's
        ("dqn", "Acrobot-v1", "Acrobot-v1"),
        ("dqn", "LunarLander-v3-goal", "LunarLander-v3"),
    ],
)
def test_auto_applies_the_tasks_file(recipe, task, file):
    cfg = load_config(recipe, [f"task={task}"])
    assert cfg.tuned == file
    for key, expected in tuned_values(recipe, file).items():
        assert value(cfg, key) == expected, key


def test_command_line_wins_over_the_tuned_file():
    key, tuned = next(iter(tuned_values("dqn", "MountainCar-v0").items()))
    other = 12345 if not isinstance(tuned, list) else [7]
    cfg = load_config("dqn", ["task=MountainCar-v0", f"{key}={other}".replace(" ", "")])
    assert value(cfg, key) == other
    assert cfg.tuned == "MountainCar-v0"


def test_none_and_tasks_without_a_file_keep_the_recipe_defaults():
    plain = load_config("dqn", ["task=MountainCar-v0", "tuned=none"])
    default = load_config("dqn", ["task=CartPole-v1"])
    assert default.tuned == "auto"
    for key in tuned_values("dqn", "MountainCar-v0"):
        assert value(plain, key) == value(default, key), key


def test_unknown_tuned_file_is_refused_naming_the_choices():
    with pytest.raises(ConfigError, match=r"tuned='nope'.*auto, none or one of .*MountainCar-v0"):
        load_config("dqn", ["tuned=nope"])


def test_a_file_can_take_another_tasks_values_and_a_bad_name_is_refused(tmp_path, monkeypatch):
    """LunarLander-v3's file is ``same_as: Acrobot-v1`` (the zoo repeats the values): the run
    gets Acrobot's values but records its own file; a ``same_as`` naming no file is refused."""
    import chapter_trl.config as config

    lunar = load_config("dqn", ["task=LunarLander-v3"])
    acrobot = tuned_values("dqn", "Acrobot-v1")
    assert OmegaConf.load(TUNED_DIR / "dqn" / "LunarLander-v3.yaml").same_as == "Acrobot-v1"
    assert lunar.tuned == "LunarLander-v3"
    assert {key: value(lunar, key) for key in acrobot} == acrobot
    (tmp_path / "dqn").mkdir()
    (tmp_path / "dqn" / "CartPole-v1.yaml").write_text("same_as: Nope-v0\n")
    monkeypatch.setattr(config, "TUNED_DIR", tmp_path)
    with pytest.raises(ConfigError, match=r"same_as \(in .*CartPole-v1.yaml\)='Nope-v0'"):
        load_config("dqn", ["task=CartPole-v1"])
