"""Fewer triangles to render: a model's meshes simplified for the renderer only.

On a machine without a GPU a frame is rendered in software (Mesa's llvmpipe), and at 84x84 its
cost is the triangles, not the pixels: the Sawyer arm's meshes are 68.5k triangles and ~77 % of
a Meta-World frame's render time (docs/BENCHMARKS.md, "Fewer triangles"). meshoptimizer's
simplifier picks a subset of each mesh's own vertices and re-triangulates them, so only the face
lists change: vertex positions, convex hulls, inertias and therefore the physics stay bit for bit
the same (python/tests/test_meshes.py), while the frames differ by about one grey level.
"""

from __future__ import annotations

import meshoptimizer
import numpy as np

# Meshes with fewer faces than this are kept whole (boxes, handles: cheap, and their edges matter).
MIN_FACES = 500
# meshoptimizer's bound on the deformation, relative to the mesh's extent: it stops short of the
# target face count rather than move a surface further than this.
MAX_ERROR = 0.01


def simplify_faces(model, detail: float) -> tuple[int, int]:
    """Keep about `detail` (0, 1] of the faces of every mesh with >= MIN_FACES faces, in place.

    Must run before the model's first render context is made (the context uploads the meshes).
    Returns the total face count before and after.
    """
    if not 0.0 < detail <= 1.0:
        raise ValueError(f"mesh detail must be in (0, 1], got {detail}")
    before = int(model.mesh_facenum.sum())
    if detail == 1.0:
        return before, before
    for mid in range(model.nmesh):
        fa, fn = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        if fn < MIN_FACES:
            continue
        va, vn = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        faces = np.ascontiguousarray(model.mesh_face[fa : fa + fn], dtype=np.uint32)
        verts = np.ascontiguousarray(model.mesh_vert[va : va + vn], dtype=np.float32)
        dest = np.zeros(faces.size, np.uint32)
        target = max(3, int(faces.size * detail) // 3 * 3)
        k = meshoptimizer.simplify(dest, faces.reshape(-1), verts, target_index_count=target, target_error=MAX_ERROR)
        new = dest[:k].reshape(-1, 3)
        # Each corner keeps the normal (and texture coordinate) its vertex had in the original faces.
        corners = faces.reshape(-1)
        normal_of = np.zeros(vn, np.int64)
        normal_of[corners] = model.mesh_facenormal[fa : fa + fn].reshape(-1)
        model.mesh_face[fa : fa + len(new)] = new
        model.mesh_facenormal[fa : fa + len(new)] = normal_of[new]
        if model.mesh_texcoordadr[mid] >= 0:
            tex_of = np.zeros(vn, np.int64)
            tex_of[corners] = model.mesh_facetexcoord[fa : fa + fn].reshape(-1)
            model.mesh_facetexcoord[fa : fa + len(new)] = tex_of[new]
        model.mesh_facenum[mid] = len(new)
    return before, int(model.mesh_facenum.sum())
