"""ArduCopter's terrain data: asked of the ground station, block by block.

ArduPilot's terrain library keeps the ground height on grids of TERRAIN_SPACING (100 m)
points, 28 (north) x 32 (east) points per grid, filled in 4 x 4 point blocks: 56 blocks,
one bit each of a 56-bit mask (bit = 8 x block row + block column). The grids are laid
from the whole degree south-west of the position, one grid every 24 x 28 points (they
overlap by one block). While the grid under the vehicle is incomplete the vehicle sends
TERRAIN_REQUEST (the grid's south-west corner, its spacing, the mask of the blocks still
missing), at most every 2 s on each link; a ground station answers with TERRAIN_DATA, one
block each, which the vehicle keeps. TERRAIN_REPORT says what is known: spacing 0 while the
height under the vehicle is unknown, and the blocks pending and loaded.

ArduPilot's slung payload changes its landed state only where the terrain height is known:
here the "SlungPayload: landed" / "liftoff" texts need the grid (the plant's ground is flat
whether or not it is answered).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .params import ParamSpec

BLOCKS_NORTH, BLOCKS_EAST, BLOCK_POINTS = 7, 8, 4
FULL_MASK = (1 << (BLOCKS_NORTH * BLOCKS_EAST)) - 1
GRID_STEP_NORTH = (BLOCKS_NORTH - 1) * BLOCK_POINTS  # 24 points: grids overlap one block
GRID_STEP_EAST = (BLOCKS_EAST - 1) * BLOCK_POINTS  # 28
REQUEST_EVERY_S = 2.0
M_PER_DEG = 111_318.84502145034  # ArduPilot's LOCATION_SCALING_FACTOR x 1e7

SPECS = (
    ParamSpec("TERRAIN_ENABLE", 1, 0, 1, integer=True,
              description="ask the ground station for terrain data (TERRAIN_REQUEST)"),
    ParamSpec("TERRAIN_SPACING", 100, 5, 1000, integer=True,
              description="terrain grid spacing [m]"),
)  # fmt: skip


@dataclass(frozen=True)
class GridId:
    lat_e7: int  # south-west corner
    lon_e7: int
    spacing_m: int


def grid_of(lat_deg: float, lon_deg: float, spacing_m: int) -> GridId:
    """The grid a position falls in (see the module docstring)."""
    ref_lat, ref_lon = math.floor(lat_deg), math.floor(lon_deg)
    scale = max(math.cos(math.radians(ref_lat)), 0.01)  # one scale per degree: stable corners
    north_m = (lat_deg - ref_lat) * M_PER_DEG
    east_m = (lon_deg - ref_lon) * M_PER_DEG * scale
    grid_n = int(north_m // spacing_m) // GRID_STEP_NORTH
    grid_e = int(east_m // spacing_m) // GRID_STEP_EAST
    lat = ref_lat + grid_n * GRID_STEP_NORTH * spacing_m / M_PER_DEG
    lon = ref_lon + grid_e * GRID_STEP_EAST * spacing_m / (M_PER_DEG * scale)
    return GridId(round(lat * 1e7), round(lon * 1e7), spacing_m)


@dataclass
class TerrainCache:
    """The blocks received per grid, and when each link was last asked."""

    bitmaps: dict[GridId, int] = field(default_factory=dict)
    heights_m: dict[tuple[GridId, int], tuple[int, ...]] = field(default_factory=dict)
    last_request_s: dict[int, float] = field(default_factory=dict)
    accepted: int = 0
    ignored: int = 0

    def missing(self, grid: GridId) -> int:
        return FULL_MASK & ~self.bitmaps.get(grid, 0)

    def known(self, grid: GridId) -> bool:
        return self.missing(grid) == 0

    def loaded_blocks(self) -> int:
        return sum(bin(b).count("1") for b in self.bitmaps.values())

    def request_due(self, link: int, grid: GridId, now_s: float) -> bool:
        """A request for `grid` is due on `link` (blocks missing, none in the last 2 s)."""
        if self.known(grid) or now_s - self.last_request_s.get(link, -math.inf) < REQUEST_EVERY_S:
            return False
        self.last_request_s[link] = now_s
        return True

    def accept(
        self, grid: GridId, gridbit: int, heights_m: tuple[int, ...], wanted: GridId
    ) -> bool:
        """Keep a block of the grid the vehicle asked for; others are ignored (counted)."""
        if grid != wanted or not 0 <= gridbit < BLOCKS_NORTH * BLOCKS_EAST:
            self.ignored += 1
            return False
        self.bitmaps[grid] = self.bitmaps.get(grid, 0) | (1 << gridbit)
        self.heights_m[(grid, gridbit)] = heights_m
        self.accepted += 1
        return True
