"""The paper's own figures, in one place, for the reports and benchmarks to set beside ours.

Table I of Tanwani & Billard (mini-golf, Sec. IV-B), measured on its 2013 hardware: CPU
seconds per repetition, stored policies, and the empirical error of training and testing
(mean, std over 5 repetitions).
"""

from __future__ import annotations

from typing import Any

PAPER_TABLE1: dict[str, dict[str, Any]] = {
    "no-transfer": {"cpu_seconds": 333.53, "stored_policies": 250, "train": (0.901, 0.117), "test": (0.931, 0.096)},
    "eps-0.1": {"cpu_seconds": 310.49, "stored_policies": 14.2, "train": (0.972, 0.089), "test": (0.778, 0.03)},
    "eps-0.2": {"cpu_seconds": 188.66, "stored_policies": 12, "train": (0.971, 0.068), "test": (0.797, 0.032)},
    "eps-0.5": {"cpu_seconds": 78.05, "stored_policies": 8.2, "train": (1.025, 0.073), "test": (0.794, 0.038)},
}
#: the environment whose experiments Table I's figures are set beside
PAPER_TABLE1_ENVIRONMENT = "minigolf"
