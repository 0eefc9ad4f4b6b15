"""A progress bar on stderr (tqdm) that is silent when switched off.

One reporter for the two kinds of progress mwsim shows: named tasks of known number
(``mwsim bench``: :meth:`Progress.step` once per finished task) and outer iterations of a
relaxation whose count is not known in advance (``mwsim run``: :meth:`Progress.update_to`
with the iteration reached and the residual as text). tqdm is imported only when the bar
is switched on, so quiet runs do not need it.
"""

from __future__ import annotations

import sys

#: longest task label shown in front of the bar (characters)
LABEL_WIDTH = 40


class Progress:
    """A tqdm bar on stderr over ``total`` units (None: unknown, a plain counter).

    ``enabled`` False makes every method a no-op. ``unit`` names what one update counts
    ("task", "step"); ``leave`` keeps the finished bar on screen; ``mininterval`` is the
    least time between redraws (s); ``dynamic_ncols`` follows the terminal's width.
    Usable as a context manager (closed on exit).
    """

    def __init__(self, enabled: bool, total: int | None = None, *, unit: str = "task",
                 leave: bool = True, mininterval: float = 0.1, dynamic_ncols: bool = False):
        self.bar = None
        self.count = 0
        if enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=total, file=sys.stderr, unit=unit, leave=leave,
                            mininterval=mininterval, dynamic_ncols=dynamic_ncols)

    @property
    def enabled(self) -> bool:
        """True when a bar is shown."""
        return self.bar is not None

    def step(self, label: str) -> None:
        """One more unit done; ``label`` (cut to LABEL_WIDTH characters) names it."""
        self.count += 1
        if self.bar is not None:
            self.bar.set_description(label[:LABEL_WIDTH])
            self.bar.update(1)

    def update_to(self, count: int, postfix: str | None = None) -> None:
        """Move the bar to ``count`` units done; ``postfix`` is shown after it (drawn at the
        next redraw, not forced)."""
        if self.bar is not None:
            self.bar.update(count - self.count)
            if postfix is not None:
                self.bar.set_postfix_str(postfix, refresh=False)
        self.count = count

    def close(self) -> None:
        """Close the bar (it stays on screen when ``leave``)."""
        if self.bar is not None:
            self.bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False
