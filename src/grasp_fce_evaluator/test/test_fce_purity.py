"""The algorithm modules import neither rclpy nor any node (house rule), so they run without ROS."""

from __future__ import annotations

import subprocess
import sys

PURE = ["ahp", "cli", "composition", "consistency", "difference_ratio", "evaluator", "factor_table",
        "hierarchy", "membership", "model_config", "ordering", "relative_factors", "settings"]


def test_pure_modules_do_not_import_rclpy():
    code = "import sys\n" + "".join(f"import grasp_fce_evaluator.{m}\n" for m in PURE) + (
        "bad = [m for m in sys.modules if m.startswith(('rclpy', 'grasp_fce_msgs'))]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
