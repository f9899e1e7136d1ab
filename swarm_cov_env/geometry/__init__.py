"""Pure geometry kernels: convex polygons, per-swarm Voronoi cells, cell moments, densities.

Thesis sections 2.2-2.4: Voronoi partition (2.1), coverage cost (2.2)-(2.3), cell mass (2.5)
and centroid (2.6). Nothing here imports the env; all functions are pure, on numpy arrays.
"""

from .density import GaussianMixtureDensity, UniformDensity
from .polygon import (
    as_convex_polygon,
    convex_polygon_halfplanes,
    points_in_convex_polygon,
    polygon_area,
    polygon_centroid,
    project_onto_convex_polygon,
)
from .voronoi import (
    DEFAULT_QUADRATURE_ORDER,
    CellMoments,
    coverage_costs,
    swarm_cell_moments,
    voronoi_cells,
)

__all__ = [
    "as_convex_polygon",
    "polygon_area",
    "polygon_centroid",
    "convex_polygon_halfplanes",
    "points_in_convex_polygon",
    "project_onto_convex_polygon",
    "voronoi_cells",
    "swarm_cell_moments",
    "coverage_costs",
    "CellMoments",
    "DEFAULT_QUADRATURE_ORDER",
    "UniformDensity",
    "GaussianMixtureDensity",
]
