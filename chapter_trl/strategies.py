"""The 8 strategies and the words that name them, without torch: the study, the report and the
config check read them without importing the replay buffers."""

from __future__ import annotations

STRATEGIES = ("baseline", "c", "p", "h", "cp", "ch", "ph", "chp")
# The seed paper's names for the same combinations.
SEED_NAMES = {
    "cer": "c",
    "per": "p",
    "her": "h",
    "cper": "cp",
    "cher": "ch",
    "hper": "ph",
    "chper": "chp",
    "uniform": "baseline",
}


def parse_strategy(strategy: str) -> frozenset[str]:
    """The letters of a strategy word ('chp', 'CPER', 'baseline', 'pc' ...), checked."""
    word = str(strategy).strip().lower()
    word = SEED_NAMES.get(word, word)
    letters = frozenset() if word == "baseline" else frozenset(word)
    if word != "baseline" and (not letters <= set("chp") or len(letters) != len(word)):
        allowed = ", ".join(STRATEGIES) + " (or " + ", ".join(n.upper() for n in SEED_NAMES) + ")"
        raise ValueError(f"replay.strategy={strategy!r} is not a strategy; allowed: {allowed}")
    return letters
