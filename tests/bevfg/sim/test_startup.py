"""What the simulator imports at start-up: light albedo helpers, Open3D without its Plotly viewer."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]

SCRIPT = textwrap.dedent(
    """
    import sys
    import bevfg.sim.workers  # what each albedo helper process imports
    heavy = sorted(m for m in ("open3d", "cv2", "bevfg.sim.sequence", "bevfg.sim.render") if m in sys.modules)
    print("helper:", ",".join(heavy) or "-")
    from bevfg.sim import PRESETS, simulate  # the package's names still resolve (from bevfg.sim.sequence)
    assert callable(simulate) and "test" in PRESETS
    print("sequence:", "open3d" if "open3d" in sys.modules else "-")  # Open3D comes with the renderer
    import bevfg.sim.render
    print("renderer: dash" if "dash" in sys.modules or "plotly" in sys.modules else "renderer: -")
    import open3d as o3d
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]))
    fig = o3d.visualization.get_plotly_fig([pc])  # the viewer still works: imported on first use
    print("viewer:", type(fig).__name__, "dash" in sys.modules)
    """
)


def test_helpers_import_no_open3d_and_the_renderer_defers_plotly():
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], cwd=ROOT, capture_output=True, text=True, timeout=120, check=True
    ).stdout.splitlines()
    assert out == ["helper: -", "sequence: -", "renderer: -", "viewer: Figure True"]
