"""Shading of a moving mesh for the sculpt window: area-weighted vertex normals and |x − X|.

On the CPU the triangles are summed in order, so the normals are the same on every run; these
kernels are not used on CUDA (where the atomic sums would be in no fixed order).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def add_face_normals(points: wp.array(dtype=wp.vec3), triangles: wp.array(dtype=wp.vec3i),
                     normals: wp.array(dtype=wp.vec3)):
    """normals[v] += the area-weighted normal (twice the area, along the normal) of each triangle at v."""
    t = wp.tid()
    tri = triangles[t]
    a = points[tri[0]]
    n = wp.cross(points[tri[1]] - a, points[tri[2]] - a)
    wp.atomic_add(normals, tri[0], n)
    wp.atomic_add(normals, tri[1], n)
    wp.atomic_add(normals, tri[2], n)


@wp.kernel
def vertex_shading(points: wp.array(dtype=wp.vec3), rest: wp.array(dtype=wp.vec3), normals: wp.array(dtype=wp.vec3),
                   distance: wp.array(dtype=wp.float32)):
    """Unit normals (a zero normal stays zero) and the distance from the rest position."""
    i = wp.tid()
    n = normals[i]
    length = wp.length(n)
    if length > 0.0:
        normals[i] = n / length
    distance[i] = wp.length(points[i] - rest[i])


def launch_vertex_shading(points, triangles, rest, normals, distance, *, device):
    """normals = unit area-weighted vertex normals of ``points`` over ``triangles``; distance = |points − rest|."""
    normals.zero_()
    wp.launch(add_face_normals, dim=triangles.shape[0], inputs=[points, triangles], outputs=[normals], device=device)
    wp.launch(vertex_shading, dim=points.shape[0], inputs=[points, rest, normals, distance], device=device)
