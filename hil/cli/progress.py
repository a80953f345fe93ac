"""Progress on the terminal for long commands (tqdm), silent when stderr is not a TTY.

``progress_bar`` is a counted bar (steps, cycles, seconds); ``StatusLine`` is one line
rewritten in place (a running node, a HIL run). Neither prints anything when stderr is
redirected (logs, CI, tests stay clean) or when ``quiet``.
"""

from __future__ import annotations

import sys
from typing import Any

from tqdm import tqdm


def on_tty() -> bool:
    """True when stderr is an interactive terminal."""
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


def progress_bar(total: float | None, desc: str, unit: str = "it", *, quiet: bool = False,
                 **kwargs: Any) -> tqdm[Any]:
    """A tqdm bar on stderr, disabled off a TTY or with ``quiet``."""
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False,
                disable=quiet or not on_tty(), dynamic_ncols=True, **kwargs)


class StatusLine:
    """One status line on stderr, rewritten at most every ``min_interval_s``."""

    def __init__(self, desc: str, *, quiet: bool = False, min_interval_s: float = 0.5) -> None:
        self._desc = desc
        self._bar = tqdm(total=None, desc=desc, file=sys.stderr, leave=False,
                         disable=quiet or not on_tty(), bar_format="{desc}",
                         mininterval=min_interval_s, dynamic_ncols=True)

    @property
    def enabled(self) -> bool:
        return not self._bar.disable

    def show(self, text: str) -> None:
        if self.enabled:
            self._bar.set_description_str(f"{self._desc}: {text}", refresh=True)

    def close(self) -> None:
        self._bar.close()
