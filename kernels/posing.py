"""Animated input on the device: P = A + R·D, R each vertex's one-ring rotation from rest to A.

The same construction as ``warp_kelvin.scene.one_ring`` (float64 throughout): the one-ring's
least-squares deformation gradient F = C G⁻¹, with C = Σ e′ eᵀ + n′ nᵀ over the neighbours and
each pose's vertex normal scaled by its mean edge length there, G⁻¹ precomputed from the rest pose; R is the
polar factor of F (SVD, reflection removed).
"""

from typing import Any

import warp as wp


@wp.kernel
def accumulate_normals(points: wp.array(dtype=wp.vec3d), triangles: wp.array(dtype=wp.vec3i),
                       normals: wp.array(dtype=wp.vec3d)):
    """normals[v] += the area-weighted normal of every triangle at v (normals zeroed first)."""
    t = wp.tid()
    tri = triangles[t]
    a = points[tri[0]]
    n = wp.cross(points[tri[1]] - a, points[tri[2]] - a)
    wp.atomic_add(normals, tri[0], n)
    wp.atomic_add(normals, tri[1], n)
    wp.atomic_add(normals, tri[2], n)


@wp.func
def polar(F: wp.mat33d):
    U = wp.mat33d()
    s = wp.vec3d()
    V = wp.mat33d()
    wp.svd3(F, U, s, V)
    r = U * wp.transpose(V)
    if wp.determinant(r) < wp.float64(0.0):
        U[0, 2] = -U[0, 2]
        U[1, 2] = -U[1, 2]
        U[2, 2] = -U[2, 2]
        r = U * wp.transpose(V)
    return r


@wp.kernel
def pose_vertices(offsets: wp.array(dtype=wp.int32), neighbours: wp.array(dtype=wp.int32),
                  rest: wp.array(dtype=wp.vec3d), scale: wp.array(dtype=wp.float64),
                  rest_normals: wp.array(dtype=wp.vec3d), g_inverse: wp.array(dtype=wp.mat33d),
                  posed: wp.array(dtype=wp.vec3d), normals: wp.array(dtype=wp.vec3d),
                  simulated: wp.array(dtype=Any), first: wp.int32, out: wp.array(dtype=Any),
                  rotations: wp.array(dtype=wp.mat33d)):
    """out[first + i] = A_i + R_i (x_i − X_i) for the mesh's vertex i; R_i kept in ``rotations``."""
    i = wp.tid()
    R = wp.identity(n=3, dtype=wp.float64)
    start = offsets[i]
    end = offsets[i + 1]
    if end > start:
        a = posed[i]
        x0 = rest[i]
        C = wp.mat33d()
        total = wp.float64(0.0)
        for k in range(start, end):
            j = neighbours[k]
            e = posed[j] - a
            total = total + wp.length(e)
            C = C + wp.outer(e, rest[j] - x0)
        n = normals[i]
        length = wp.length(n)
        if length > wp.float64(0.0):
            n = n * (total / (wp.float64(end - start) * length))  # the posed mean edge length
        C = C + wp.outer(n, rest_normals[i])
        R = polar(C * g_inverse[i])
    rotations[i] = R
    x = simulated[first + i]
    d = wp.vec3d(wp.float64(x[0]), wp.float64(x[1]), wp.float64(x[2])) - rest[i]
    p = posed[i] + R * d
    out[first + i] = type(x)(type(x[0])(p[0]), type(x[0])(p[1]), type(x[0])(p[2]))


@wp.kernel
def pose_probes(rest: wp.array(dtype=wp.vec3d), posed: wp.array(dtype=wp.vec3d),
                rotations: wp.array(dtype=wp.mat33d), simulated: wp.array(dtype=Any), first: wp.int32,
                probes: wp.int32, out: wp.array(dtype=Any)):
    """The six probes of the mesh's vertex i ride with it: A_i + R_i (probe − X_i)."""
    tid = wp.tid()
    i = tid // 6
    row = probes + (first + i) * 6 + tid % 6
    x = simulated[row]
    d = wp.vec3d(wp.float64(x[0]), wp.float64(x[1]), wp.float64(x[2])) - rest[i]
    p = posed[i] + rotations[i] * d
    out[row] = type(x)(type(x[0])(p[0]), type(x[0])(p[1]), type(x[0])(p[2]))


def launch_pose(topology, posed, simulated, first, out, *, probes=None, device):
    """Pose one mesh: ``topology`` = (offsets, neighbours, rest, scale, rest_normals, g_inverse,
    triangles, normals scratch, rotations scratch) on the device; ``posed`` its (n,) vec3d pose A;
    ``simulated``/``out`` the scene's state arrays, the mesh starting at row ``first``; ``probes``:
    the row where the scene's probe points start (six per vertex), or None."""
    offsets, neighbours, rest, scale, rest_normals, g_inverse, triangles, normals, rotations = topology
    n = rest.shape[0]
    normals.zero_()
    wp.launch(accumulate_normals, dim=triangles.shape[0], inputs=[posed, triangles], outputs=[normals], device=device)
    wp.launch(pose_vertices, dim=n, inputs=[offsets, neighbours, rest, scale, rest_normals, g_inverse, posed,
                                            normals, simulated, first], outputs=[out, rotations], device=device)
    if probes is not None:
        wp.launch(pose_probes, dim=6 * n, inputs=[rest, posed, rotations, simulated, first, probes], outputs=[out],
                  device=device)
