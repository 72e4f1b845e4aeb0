"""Where the shared reference material (article table, real rosbag2 samples) lies.

A clone has `shared/` beside it (`<clone>/../shared/reference`), in CI as on a
developer's machine; GRASP_FCE_REFERENCE points elsewhere if needed.
"""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = Path(os.environ.get("GRASP_FCE_REFERENCE", ROOT.parent / "shared" / "reference"))
PAPER_TABLE1 = REFERENCE / "paper_table1.json"
ROSBAG2_SAMPLES = REFERENCE / "rosbag2_samples"
