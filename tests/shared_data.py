"""Where the project's shared test data lives, and how tests that need it say so.

The data is ``../shared/data`` next to the checkout, or ``$DYNHAIR_SHARED_DATA``. A test
that reads it is decorated with ``@needs_shared(path, ...)``: where a path is missing the
test is skipped (a user's checkout may not have the data), except under CI (``$CI`` set
to anything but ``""``, ``0``, ``false`` or ``no``; CI services set ``CI=true``), where
it fails with the missing paths, so that a CI machine without the data cannot pass by
skipping.
"""

import functools
import os
from pathlib import Path

import pytest

SHARED_DATA = Path(os.environ.get("DYNHAIR_SHARED_DATA",
                                  Path(__file__).resolve().parents[1].parent / "shared" / "data"))


def in_ci() -> bool:
    """Whether ``$CI`` asks for a strict run (missing shared data fails instead of skipping)."""
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def needs_shared(*paths: Path):
    """Decorator for a test that reads ``paths`` (under :data:`SHARED_DATA`).

    Parameters
    ----------
    *paths : Path
        Files or folders the test reads.

    Returns
    -------
    callable
        The test unchanged when every path exists; else a skip mark, or under CI a
        wrapper that fails the test naming the missing paths.
    """
    missing = [p for p in paths if not Path(p).exists()]
    if not missing:
        return lambda test: test
    reason = (f"shared data not present: {', '.join(str(p) for p in missing)} "
              "(check out ../shared/data next to the repository or set DYNHAIR_SHARED_DATA)")
    if not in_ci():
        return pytest.mark.skip(reason=reason)

    def fail_instead(test):
        @functools.wraps(test)  # keeps the signature, so pytest passes the same fixtures
        def failing(*args, **kwargs):
            pytest.fail(f"CI run: {reason}")

        return failing

    return fail_instead
