"""The robot's prediction, shown in Meshcat: the grid cell it is about to assist is lit and
a pin stands over it, live and in the recorded replay, until the person fills a cell."""

from __future__ import annotations

from pydrake.geometry import Box, Cylinder, Meshcat, Rgba
from pydrake.math import RigidTransform

from tcirl_drake.task.grid import AssemblyGrid
from tcirl_drake.task.layout import GridPlacement

PATH = "/tcirl/prediction"
COLOUR = Rgba(0.1, 0.85, 0.25, 0.55)
PIN_LENGTH = 0.20
RECORDING_FRAME = 1 / 64   # Meshcat.StartRecording's default frames per second


class PredictionMarker:
    def __init__(self, meshcat: Meshcat, placement: GridPlacement, grid: AssemblyGrid):
        self._meshcat, self._placement, self._grid = meshcat, placement, grid
        size = 0.9 * placement.cell_size
        meshcat.SetObject(f"{PATH}/cell", Box(size, size, 0.003), COLOUR)
        meshcat.SetObject(f"{PATH}/pin", Cylinder(0.004, PIN_LENGTH), COLOUR)
        meshcat.SetTransform(f"{PATH}/pin", RigidTransform([0, 0, PIN_LENGTH / 2]))
        self.shown: int | None = None
        self._pose: RigidTransform | None = None
        self.hide(0.0)

    def show(self, location: int, t: float) -> None:
        x, y, z = self._placement.cell_centre(self._grid, location)
        if self._pose is not None:
            # The replay interpolates poses between key frames: pin the last one just
            # before, so the marker jumps to the new cell instead of gliding there.
            self._meshcat.SetTransform(PATH, self._pose, max(t - 2 * RECORDING_FRAME, 0.0))
        self._pose = RigidTransform([x, y, z + 0.002])
        self._meshcat.SetTransform(PATH, self._pose, t)
        self._meshcat.SetProperty(PATH, "visible", True, t)
        self.shown = location

    def hide(self, t: float) -> None:
        self._meshcat.SetProperty(PATH, "visible", False, t)
        self.shown = None
