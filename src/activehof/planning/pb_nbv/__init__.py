"""PB-NBV, the projection-based next-best-view planner (Jia et al., RA-L 2025), as a baseline.

:mod:`.voxel_states` (five voxel states and the growing box B), :mod:`.ellipsoids` (MVEE and
dual-quadric projection), :mod:`.partition` (global partitioning) and :mod:`.planner` (GMM
clustering with BIC, the score F and the planner). Registered as ``pb-nbv``.
"""

from activehof.planning.pb_nbv.ellipsoids import Ellipsoid, image_conic, mvee, projected_pixels
from activehof.planning.pb_nbv.partition import allowed_sectors, sectors
from activehof.planning.pb_nbv.planner import PBNBVConfig, PBNBVPlanner, fit_ellipsoids
from activehof.planning.pb_nbv.voxel_states import State, VoxelStates

__all__ = ["Ellipsoid", "PBNBVConfig", "PBNBVPlanner", "State", "VoxelStates",
           "allowed_sectors", "fit_ellipsoids", "image_conic", "mvee", "projected_pixels",
           "sectors"]
