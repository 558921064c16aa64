"""Contact geometry of the shelled spheres (docs/models/hertz.md): the per-run shape struct, the
per-contact struct the normal laws read, pair and wall shapes, contact circles.

A particle of nominal radius R (it includes the adsorbed water layer) has the core radius
R - water_shell and the DEM radius R + contact_shell; the DEM spheres of a pair overlap by
delta = delta_h - s at nominal gap s = r - R_1 - R_2, delta_h = 2 contact_shell. Kernel units
(nm, ps, ag).
"""
import math

import taichi as ti

# Per run: the shells, the adsorbed water layer h_w(RH), the surface-tension class limits of the
# capillary law (core diameters, nm) and the interaction reach beyond the nominal contact (nm).
ShapeT = ti.types.struct(water_shell=ti.f64, contact_shell=ti.f64, delta_h=ti.f64, water_layer=ti.f64,
                         class_limit_0=ti.f64, class_limit_1=ti.f64, class_limit_2=ti.f64, reach=ti.f64)
# Per contact, what a normal law reads: nominal gap s, DEM overlap delta, normal relative
# velocity v_n (> 0 separating), reduced DEM radius R*, harmonic meniscus radius r_w, harmonic
# core radius r_c = 2 r_1 r_2/(r_1 + r_2), core gap D = s + 2 water_shell, surface-tension class
# and the calibrated repulsion stiffness k_n.
ContactT = ti.types.struct(s=ti.f64, delta=ti.f64, v_n=ti.f64, r_star=ti.f64, r_w=ti.f64, r_c=ti.f64,
                           core_gap=ti.f64, cls=ti.i32, k_n=ti.f64)


@ti.func
def _size_class(core_radius, S: ti.template()) -> ti.i32:
    d = 2.0 * core_radius
    return ti.cast(d >= S.class_limit_0, ti.i32) + ti.cast(d >= S.class_limit_1, ti.i32) + \
        ti.cast(d >= S.class_limit_2, ti.i32)


@ti.func
def pair_contact(s, v_n, k_n, r_i, r_j, S: ti.template()):
    """ContactT of two spheres of nominal radii r_i, r_j at nominal gap s (nm), normal velocity v_n."""
    d_i, d_j = r_i + S.contact_shell, r_j + S.contact_shell
    c_i, c_j = r_i - S.water_shell, r_j - S.water_shell
    w_i, w_j = c_i + S.water_layer, c_j + S.water_layer
    return ContactT(s=s, delta=S.delta_h - s, v_n=v_n, r_star=d_i * d_j / (d_i + d_j),
                    r_w=2.0 * w_i * w_j / (w_i + w_j), r_c=2.0 * c_i * c_j / (c_i + c_j),
                    core_gap=s + 2.0 * S.water_shell, cls=_size_class(ti.min(c_i, c_j), S), k_n=k_n)


@ti.func
def wall_contact(s, v_n, k_n, r_i, S: ti.template()):
    """pair_contact of a sphere of nominal radius r_i and a flat wall (the other radius infinite)."""
    c_i = r_i - S.water_shell
    return ContactT(s=s, delta=S.delta_h - s, v_n=v_n, r_star=r_i + S.contact_shell,
                    r_w=2.0 * (c_i + S.water_layer), r_c=2.0 * c_i, core_gap=s + 2.0 * S.water_shell,
                    cls=_size_class(c_i, S), k_n=k_n)


@ti.func
def contact_area(r_i, r_j, r):
    """Area (nm^2) of the circle where spheres of radii r_i, r_j at centre distance r intersect:
    pi [r_i^2 - ((r_i^2 - r_j^2 + r^2) / (2 r))^2], 0 when they do not."""
    x = (r_i * r_i - r_j * r_j + r * r) / (2.0 * r)
    return math.pi * ti.max(r_i * r_i - x * x, 0.0)


@ti.func
def wall_contact_area(r_i, h):
    """Area (nm^2) of the circle where a sphere of radius r_i at distance h from a plane cuts it."""
    return math.pi * ti.max(r_i * r_i - h * h, 0.0)


@ti.func
def rotate_into_plane(xi, n):
    """A history vector xi projected onto the plane normal to n, its length kept (the contact
    plane turns with the pair)."""
    length = xi.norm()
    t = xi - xi.dot(n) * n
    t_len = t.norm()
    out = t * 0.0
    if t_len > 0.0:
        out = t * (length / t_len)
    return out
