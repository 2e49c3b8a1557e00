"""Where the project's shared test data lives (``../shared/data`` next to the checkout, or
``$DYNHAIR_SHARED_DATA``). Tests that use it skip when it is absent: users and CI may not
have it."""

import os
from pathlib import Path

SHARED_DATA = Path(os.environ.get("DYNHAIR_SHARED_DATA",
                                  Path(__file__).resolve().parents[1].parent / "shared" / "data"))
