"""Synthetic robot cells, headset scans and hand recordings, with ground truth.

Public API:

- :class:`SimulateConfig` (``hgcli.sim.config``): every parameter, units in its comments.
- :func:`make_scan` ``(cfg) -> SimScan``: the spatial mesh a headset would have made of the
  cell (``SimScan.mesh``), what each triangle came from (``face_labels``), the true and
  the seed robot_base2world (4x4), the joint state at seed time, the scan viewpoints and
  the cell itself (for pictures and checks); no hands. Registration tests call this.
- :func:`simulate` ``(cfg, out, *, overwrite=False) -> Path``: writes a whole canonical
  session directory (spatial mesh, hands, head, ``session.toml``) plus
  ``ground_truth.toml`` (+ ``ground_truth/*.npy``) and ``simulate.toml`` (the effective
  config), and returns its path.

Layout of the ground truth: docs/simulate.md.
"""

from hgcli.sim.config import SimulateConfig
from hgcli.sim.scan import SimScan, make_scan
from hgcli.sim.session import command_line, simulate

__all__ = ["SimScan", "SimulateConfig", "command_line", "make_scan", "simulate"]
