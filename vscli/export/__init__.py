"""Export run folders to the tools the field uses: Foxglove (MCAP) and evo (TUM trajectories).

``export_mcap(runs, out)`` writes one MCAP file with Foxglove's well-known schemas and a layout
beside it; ``export_tum(run, out)`` writes a run's camera and object trajectories as TUM files.
Topics, schemas, frames and files: ``docs/export.md``.
"""

from __future__ import annotations

from vscli.export.mcap import SCHEMAS, ExportResult, export_mcap
from vscli.export.poses import fit_rigid, fit_rigid_series, project
from vscli.export.runs import ExportError, RunStreams, load_run, run_kind

__all__ = [
    "SCHEMAS",
    "ExportError",
    "ExportResult",
    "RunStreams",
    "export_mcap",
    "fit_rigid",
    "fit_rigid_series",
    "load_run",
    "project",
    "run_kind",
]
