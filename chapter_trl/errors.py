"""The errors a bad setting raises, and the check that raises them: the package's ground floor.

Every layer checks its own settings (a sampler its alpha, an agent its learning rate, the run its
budget) and names the key, the value and what is allowed in one message. So the check lives
below every layer and imports nothing of the package: a replay component or an agent can be used
on its own, without the run layer (configs, the loop, studies) coming with it."""

from __future__ import annotations

from enum import StrEnum


class ConfigError(ValueError):
    """A config value that cannot work; the message names the key, the value and what is allowed."""


def require(ok: bool, key: str, value, allowed: str) -> None:
    """Raise ConfigError naming ``key``, its ``value`` and what is ``allowed`` unless ``ok``."""
    if not ok:
        shown = str(value) if isinstance(value, StrEnum) else value  # a choice, as written
        raise ConfigError(f"{key}={shown!r} is not allowed; {key} must be {allowed}")
