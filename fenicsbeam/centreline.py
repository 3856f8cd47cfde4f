"""Reference centrelines of beams, parametrised by exact arc length, with a section frame.

A centreline is a curve r(s), s in [0, L], with |dr/ds| = 1, and a right-handed orthonormal
reference frame F(s) = [d1 | d2 | d3] (columns) with d3 = dr/ds and d2 = d3 x d1.

Three kinds of centreline are built from a :class:`~fenicsbeam.scene.Beam`:

* :class:`Straight` (``beam.end``): r(s) = start + s t, constant frame.
* :class:`CircularArc` (``beam.arc``): exact circle; F(s) = Rot(a, s / R) F(0).
* :class:`SplineCurve` (``beam.mesh``): a C2 not-a-knot cubic spline through the ordered nodes
  of a chain of line elements read from a gmsh MSH 4.1 ASCII or an inline-XML XDMF file; d1 is
  carried by the rotation-minimising (parallel-transport) frame.

The section axis d1 at s = 0 is ``beam.normal`` projected orthogonal to the tangent t,
d1 = (n - (n.t) t) / |n - (n.t) t|, or, when ``beam.normal`` is ``None``, the global basis
vector e_i with the smallest |t . e_i| (ties broken in the order x, y, z), projected likewise.

Only numpy is used, so a centreline is built on every rank before any collective call.
"""

from __future__ import annotations

import math
import weakref
import xml.etree.ElementTree as ET
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from fenicsbeam.scene import Beam, SceneError

__all__ = [
    "Centreline",
    "CircularArc",
    "SplineCurve",
    "Straight",
    "centreline",
    "default_normal",
    "frame_to_quaternion",
    "quaternion_to_matrix",
    "read_chain",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Sub-steps of the rotation-minimising-frame grid per spline segment.
RMF_SUBSTEPS = 64
#: Gauss-Legendre points per spline segment for the arc length.
GAUSS_POINTS = 8
_GL_X, _GL_W = np.polynomial.legendre.leggauss(GAUSS_POINTS)
#: Relative tolerance (of the curve size) for ``beam.start`` to lie at a chain end.
START_TOLERANCE = 1e-8


def _as_parameter(s: npt.ArrayLike) -> FloatArray:
    """Arc-length samples as a float array of shape (n,) (a scalar gives n = 1)."""
    arr = np.asarray(s, dtype=np.float64)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f"arc-length samples must have shape (n,), got {arr.shape}")
    return arr


def _unit(v: Sequence[float] | FloatArray, what: str) -> FloatArray:
    """``v / |v|`` as shape (3,); ``ValueError`` naming ``what`` if v is zero or not finite."""
    a = np.asarray(v, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(a))
    if not np.all(np.isfinite(a)) or norm == 0.0:
        raise SceneError(f"{what} must be a finite non-zero vector, got {tuple(a.tolist())}")
    return a / norm


def default_normal(tangent: FloatArray) -> FloatArray:
    """The global basis vector least aligned with a unit tangent.

    Args:
        tangent: unit tangent t, shape (3,).

    Returns:
        e_i with i = argmin |t . e_i| = argmin |t_i|, shape (3,); ties (to 1e-12) are broken
        in the order x, y, z.
    """
    a = np.abs(tangent)
    i = int(np.flatnonzero(a <= a.min() + 1e-12)[0])
    e = np.zeros(3)
    e[i] = 1.0
    return e


def _start_frame(name: str, normal: Sequence[float] | None, tangent: FloatArray) -> FloatArray:
    """Reference frame at s = 0 from the unit tangent and the beam's ``normal``.

    Args:
        name: the beam's name (for error messages).
        normal: ``beam.normal``, shape (3,), or ``None`` for :func:`default_normal`.
        tangent: tangent d3 at s = 0, shape (3,).

    Returns:
        F(0) = [d1 | d2 | d3], shape (3, 3), with d3 = t / |t|,
        d1 = (n - (n.t) t) / |n - (n.t) t| and d2 = d3 x d1.

    Raises:
        SceneError: ``normal`` is zero or (nearly) parallel to the tangent.
    """
    t = tangent / np.linalg.norm(tangent)
    n = default_normal(t) if normal is None else _unit(normal, f"beam {name!r}: normal")
    d1 = n - np.dot(n, t) * t
    norm = float(np.linalg.norm(d1))
    if norm < 1e-8:
        raise SceneError(
            f"beam {name!r}: normal {tuple(n.tolist())} is parallel to the tangent "
            f"{tuple(t.tolist())} at the start"
        )
    d1 /= norm
    d2 = np.array(  # t x d1 (numpy's cross of one pair is 20 microseconds)
        [t[1] * d1[2] - t[2] * d1[1], t[2] * d1[0] - t[0] * d1[2], t[0] * d1[1] - t[1] * d1[0]]
    )
    return np.column_stack([d1, d2, t])


def _orthonormalise(d1: FloatArray, d3: FloatArray) -> FloatArray:
    """Frames from unit tangents and approximate normals.

    Args:
        d1: approximate section axes, shape (n, 3).
        d3: unit tangents, shape (n, 3).

    Returns:
        [d1' | d3 x d1' | d3], shape (n, 3, 3), with d1' = d1 - (d1.d3) d3 normalised.
    """
    d3 = d3 / np.linalg.norm(d3, axis=1, keepdims=True)
    d1 = d1 - np.einsum("ij,ij->i", d1, d3)[:, None] * d3
    d1 = d1 / np.linalg.norm(d1, axis=1, keepdims=True)
    d2 = np.cross(d3, d1)
    return np.stack([d1, d2, d3], axis=2)


@dataclass(frozen=True, eq=False)
class Centreline(ABC):
    """A reference centreline r(s), s in [0, length], with its section frame.

    Attributes:
        length: arc length L (length).
    """

    length: float

    @abstractmethod
    def position(self, s: npt.ArrayLike) -> FloatArray:
        """Reference positions r(s).

        Args:
            s: arc lengths, shape (n,).

        Returns:
            Positions, shape (n, 3).
        """

    @abstractmethod
    def frame(self, s: npt.ArrayLike) -> FloatArray:
        """Reference section frames F(s) = [d1 | d2 | d3].

        Args:
            s: arc lengths, shape (n,).

        Returns:
            Frames, shape (n, 3, 3); the columns are d1, d2, d3 with d3 = dr/ds and
            d2 = d3 x d1 (right-handed, orthonormal).
        """

    def tangent(self, s: npt.ArrayLike) -> FloatArray:
        """Unit tangents d3(s) = dr/ds, shape (n, 3)."""
        return self.frame(s)[:, :, 2]


@dataclass(frozen=True, eq=False)
class Straight(Centreline):
    """A straight centreline r(s) = start + s t with a constant frame.

    Attributes:
        start: r(0), shape (3,).
        frame0: the constant frame [d1 | d2 | d3], shape (3, 3).
    """

    start: FloatArray
    frame0: FloatArray

    def position(self, s: npt.ArrayLike) -> FloatArray:
        """Positions start + s d3, shape (n, 3)."""
        sv = _as_parameter(s)
        return self.start[None, :] + sv[:, None] * self.frame0[None, :, 2]

    def frame(self, s: npt.ArrayLike) -> FloatArray:
        """The constant frame repeated, shape (n, 3, 3)."""
        sv = _as_parameter(s)
        return np.repeat(self.frame0[None, :, :], sv.size, axis=0)


def _rotation(axis: FloatArray, phi: FloatArray) -> FloatArray:
    """Rotations about a unit axis (Rodrigues).

    Args:
        axis: unit axis a, shape (3,).
        phi: angles (radians), shape (n,).

    Returns:
        Rot(a, phi) = cos(phi) I + sin(phi) [a]x + (1 - cos(phi)) a a^T, shape (n, 3, 3).
    """
    c = np.cos(phi)[:, None, None]
    sn = np.sin(phi)[:, None, None]
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return c * np.eye(3) + sn * k + (1.0 - c) * np.outer(axis, axis)


@dataclass(frozen=True, eq=False)
class CircularArc(Centreline):
    """A circular arc: r(s) = c + R (sin(s/R) t0 - cos(s/R) n0), F(s) = Rot(a, s/R) F(0).

    Here t0 is the unit start tangent, a the unit turning axis (a . t0 = 0),
    n0 = a x t0 the unit vector from the start towards the centre c = r(0) + R n0.

    Attributes:
        centre: c, shape (3,).
        radius: R (length).
        axis: a, shape (3,).
        tangent0: t0, shape (3,).
        normal0: n0, shape (3,).
        frame0: F(0), shape (3, 3).
    """

    centre: FloatArray
    radius: float
    axis: FloatArray
    tangent0: FloatArray
    normal0: FloatArray
    frame0: FloatArray

    def position(self, s: npt.ArrayLike) -> FloatArray:
        """Positions on the circle, shape (n, 3)."""
        phi = _as_parameter(s) / self.radius
        return self.centre[None, :] + self.radius * (
            np.sin(phi)[:, None] * self.tangent0[None, :]
            - np.cos(phi)[:, None] * self.normal0[None, :]
        )

    def frame(self, s: npt.ArrayLike) -> FloatArray:
        """Frames Rot(a, s/R) F(0), shape (n, 3, 3)."""
        phi = _as_parameter(s) / self.radius
        return _rotation(self.axis, phi) @ self.frame0


# --------------------------------------------------------------------------------------------
# Cubic spline
# --------------------------------------------------------------------------------------------


def _spline_slopes(t: FloatArray, p: FloatArray) -> FloatArray:
    """Nodal derivatives of the C2 not-a-knot cubic spline interpolant.

    Solves, for the slopes s_i = p'(t_i) with h_i = t_{i+1} - t_i and m_i = (p_{i+1} - p_i)/h_i,
    h_i s_{i-1} + 2 (h_{i-1} + h_i) s_i + h_{i-1} s_{i+1} = 3 (h_i m_{i-1} + h_{i-1} m_i)
    for interior nodes, closed by continuity of p''' at t_1 and t_{n-2} (not-a-knot). The two
    end equations are eliminated first, which leaves a strictly diagonally dominant
    tridiagonal system solved by the Thomas algorithm. Two nodes give the chord, three the
    interpolating parabola.

    Args:
        t: strictly increasing parameters, shape (n,), n >= 2.
        p: values, shape (n, 3).

    Returns:
        Slopes, shape (n, 3).
    """
    n = t.size
    h = np.diff(t)
    m = np.diff(p, axis=0) / h[:, None]
    if n == 2:
        return np.vstack([m[0], m[0]])
    if n == 3:
        c = (m[1] - m[0]) / (t[2] - t[0])
        return np.vstack([m[0] - c * h[0], m[0] + c * h[0], m[0] + c * (2.0 * h[1] + h[0])])
    d0 = h[0] + h[1]
    b0 = ((h[0] + 2.0 * d0) * h[1] * m[0] + h[0] ** 2 * m[1]) / d0
    d1 = h[-2] + h[-1]
    bn = (h[-1] ** 2 * m[-2] + (2.0 * d1 + h[-1]) * h[-2] * m[-1]) / d1
    # Rows i = 1 .. n-2 for unknowns s_1 .. s_{n-2}.
    k = n - 2
    diag = 2.0 * (h[:-1] + h[1:])
    sub = h[1:].copy()  # coefficient of s_{i-1} in row i (used for i >= 2)
    sup = h[:-1].copy()  # coefficient of s_{i+1} in row i (used for i <= n-3)
    rhs = 3.0 * (h[1:, None] * m[:-1] + h[:-1, None] * m[1:])
    diag[0] = d0
    rhs[0] -= b0
    diag[-1] = d1
    rhs[-1] -= bn
    cp = np.zeros(k)
    dp = np.zeros((k, 3))
    cp[0] = sup[0] / diag[0]
    dp[0] = rhs[0] / diag[0]
    for i in range(1, k):
        den = diag[i] - sub[i] * cp[i - 1]
        cp[i] = sup[i] / den
        dp[i] = (rhs[i] - sub[i] * dp[i - 1]) / den
    inner = np.zeros((k, 3))
    inner[-1] = dp[-1]
    for i in range(k - 2, -1, -1):
        inner[i] = dp[i] - cp[i] * inner[i + 1]
    s0 = (b0 - d0 * inner[0]) / h[1]
    sn = (bn - d1 * inner[-1]) / h[-2]
    return np.vstack([s0, inner, sn])


def _hermite_coefficients(t: FloatArray, p: FloatArray, slopes: FloatArray) -> FloatArray:
    """Monomial coefficients of each spline segment in the local parameter tau = t - t_i.

    p(tau) = c0 + c1 tau + c2 tau^2 + c3 tau^3 with c0 = p_i, c1 = s_i,
    c2 = (3 m_i - 2 s_i - s_{i+1}) / h_i, c3 = (s_i + s_{i+1} - 2 m_i) / h_i^2.

    Args:
        t: parameters, shape (n,).
        p: values, shape (n, 3).
        slopes: nodal derivatives, shape (n, 3).

    Returns:
        Coefficients, shape (n - 1, 4, 3).
    """
    h = np.diff(t)[:, None]
    m = np.diff(p, axis=0) / h
    c2 = (3.0 * m - 2.0 * slopes[:-1] - slopes[1:]) / h
    c3 = (slopes[:-1] + slopes[1:] - 2.0 * m) / h**2
    return np.stack([p[:-1], slopes[:-1], c2, c3], axis=1)


def _double_reflection(
    x0: FloatArray, t0: FloatArray, r0: FloatArray, x1: FloatArray, t1: FloatArray
) -> FloatArray:
    """One double-reflection step of the rotation-minimising frame (Wang et al. 2008).

    With v1 = x1 - x0: r_L = r0 - 2 (v1.r0)/(v1.v1) v1, t_L = t0 - 2 (v1.t0)/(v1.v1) v1;
    with v2 = t1 - t_L: r1 = r_L - 2 (v2.r_L)/(v2.v2) v2. A zero v1 or v2 skips its reflection.

    Args:
        x0: start points, shape (n, 3).
        t0: unit tangents at x0, shape (n, 3).
        r0: section axes at x0, shape (n, 3).
        x1: end points, shape (n, 3).
        t1: unit tangents at x1, shape (n, 3).

    Returns:
        Section axes r1 at x1, shape (n, 3).
    """
    v1 = x1 - x0
    c1 = np.einsum("ij,ij->i", v1, v1)
    f1 = np.divide(2.0, c1, out=np.zeros_like(c1), where=c1 > 0.0)
    r_l = r0 - (f1 * np.einsum("ij,ij->i", v1, r0))[:, None] * v1
    t_l = t0 - (f1 * np.einsum("ij,ij->i", v1, t0))[:, None] * v1
    v2 = t1 - t_l
    c2 = np.einsum("ij,ij->i", v2, v2)
    f2 = np.divide(2.0, c2, out=np.zeros_like(c2), where=c2 > 0.0)
    return r_l - (f2 * np.einsum("ij,ij->i", v2, r_l))[:, None] * v2


def _reflection_pair(x0: FloatArray, t0: FloatArray, x1: FloatArray, t1: FloatArray) -> FloatArray:
    """The rotation H2 H1 of :func:`_double_reflection` as matrices, shape (n, 3, 3)."""
    eye = np.eye(3)
    v1 = x1 - x0
    c1 = np.einsum("ij,ij->i", v1, v1)
    f1 = np.divide(2.0, c1, out=np.zeros_like(c1), where=c1 > 0.0)
    h1 = eye - f1[:, None, None] * np.einsum("ij,ik->ijk", v1, v1)
    t_l = np.einsum("ijk,ik->ij", h1, t0)
    v2 = t1 - t_l
    c2 = np.einsum("ij,ij->i", v2, v2)
    f2 = np.divide(2.0, c2, out=np.zeros_like(c2), where=c2 > 0.0)
    h2 = eye - f2[:, None, None] * np.einsum("ij,ik->ijk", v2, v2)
    return h2 @ h1


def _prefix_products(mats: FloatArray) -> FloatArray:
    """Cumulative products P_k = M_k M_{k-1} ... M_0 (Hillis-Steele scan), shape (n, 3, 3)."""
    prod = mats.copy()
    offset = 1
    while offset < prod.shape[0]:
        prod[offset:] = prod[offset:] @ prod[:-offset]
        offset *= 2
    return prod


@dataclass(frozen=True, eq=False)
class SplineCurve(Centreline):
    """A C2 cubic spline through ordered nodes, reparametrised by exact arc length.

    The spline parameter is the cumulative chord length t; segment i is
    p_i(tau) = sum_k c_ik tau^k on tau in [0, h_i]. Its arc length is
    S_i(tau) = int_0^tau |p_i'| by Gauss-Legendre quadrature, and s -> (i, tau) is found by
    Newton's method on S_i(tau) = s - S_i0. The section axis d1 is carried from s = 0 by the
    rotation-minimising frame, precomputed by double reflection on a grid of
    ``RMF_SUBSTEPS`` equal parameter steps per segment, and evaluated at any s by one more
    double reflection from the grid point below.

    Attributes:
        nodes: interpolated nodes, shape (N + 1, 3).
        knots: chord-length parameters t_i, shape (N + 1,).
        coefficients: segment coefficients c_ik, shape (N, 4, 3).
        cumulative: arc length at each node, shape (N + 1,).
        grid_tau: local parameter of each grid point, shape (G,).
        grid_segment: segment of each grid point, shape (G,).
        grid_position: positions of the grid points, shape (G, 3).
        grid_tangent: unit tangents at the grid points, shape (G, 3).
        grid_normal: transported d1 at the grid points, shape (G, 3).
        source: file the nodes came from (for messages).
    """

    nodes: FloatArray
    knots: FloatArray
    coefficients: FloatArray
    cumulative: FloatArray
    grid_tau: FloatArray
    grid_segment: IntArray
    grid_position: FloatArray
    grid_tangent: FloatArray
    grid_normal: FloatArray
    source: str = "<nodes>"

    @classmethod
    def through(
        cls,
        nodes: npt.ArrayLike,
        normal: Sequence[float] | None = None,
        name: str = "<beam>",
        source: str = "<nodes>",
    ) -> SplineCurve:
        """Build the spline through ordered nodes.

        Args:
            nodes: ordered nodes, shape (N + 1, 3), N >= 1, consecutive nodes distinct.
            normal: reference d1 direction at s = 0 (``beam.normal``), shape (3,), or
                ``None`` for :func:`default_normal`.
            name: the beam's name (for error messages).
            source: where the nodes came from (for error messages).

        Returns:
            The spline curve.

        Raises:
            SceneError: too few, non-finite or coincident consecutive nodes, or a normal
                parallel to the start tangent.
        """
        p = np.asarray(nodes, dtype=np.float64)
        who = f"beam {name!r}: {source}"
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 2:
            raise SceneError(f"{who}: a centreline needs at least 2 nodes of 3 coordinates")
        if not np.all(np.isfinite(p)):
            raise SceneError(f"{who}: node coordinates must be finite")
        chords = np.linalg.norm(np.diff(p, axis=0), axis=1)
        size = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
        if size == 0.0 or np.any(chords <= 1e-12 * size):
            raise SceneError(f"{who}: consecutive centreline nodes coincide")
        knots = np.concatenate([[0.0], np.cumsum(chords)])
        coeffs = _hermite_coefficients(knots, p, _spline_slopes(knots, p))
        nseg = chords.size
        seg_len = _arc_length(coeffs, np.arange(nseg), chords)
        cumulative = np.concatenate([[0.0], np.cumsum(seg_len)])

        # Rotation-minimising frame on the grid.
        sub = np.arange(RMF_SUBSTEPS, dtype=np.float64) / RMF_SUBSTEPS
        grid_segment = np.concatenate([np.repeat(np.arange(nseg), RMF_SUBSTEPS), [nseg - 1]])
        grid_tau = np.concatenate([(chords[:, None] * sub[None, :]).ravel(), [chords[-1]]])
        gx = _evaluate(coeffs, grid_segment, grid_tau, 0)
        gt = _evaluate(coeffs, grid_segment, grid_tau, 1)
        gt /= np.linalg.norm(gt, axis=1, keepdims=True)
        f0 = _start_frame(name, normal, gt[0])
        prod = _prefix_products(_reflection_pair(gx[:-1], gt[:-1], gx[1:], gt[1:]))
        gr = np.vstack([f0[:, 0], np.einsum("ijk,k->ij", prod, f0[:, 0])])
        gr = _orthonormalise(gr, gt)[:, :, 0]
        return cls(
            length=float(cumulative[-1]),
            nodes=p,
            knots=knots,
            coefficients=coeffs,
            cumulative=cumulative,
            grid_tau=grid_tau,
            grid_segment=grid_segment.astype(np.int64),
            grid_position=gx,
            grid_tangent=gt,
            grid_normal=gr,
            source=source,
        )

    def locate(self, s: npt.ArrayLike) -> tuple[IntArray, FloatArray]:
        """Spline segment and local parameter of arc lengths.

        Solves S_i(tau) = s - S_i0 for tau in [0, h_i] by Newton's method,
        tau <- tau - (S_i(tau) - (s - S_i0)) / |p_i'(tau)|, to 1e-14 relative to h_i.
        Arc lengths outside [0, L] are clipped to it.

        Args:
            s: arc lengths, shape (n,).

        Returns:
            Segment indices i, shape (n,), and local parameters tau, shape (n,).
        """
        sv = np.clip(_as_parameter(s), 0.0, self.length)
        nseg = self.coefficients.shape[0]
        seg = np.clip(np.searchsorted(self.cumulative, sv, side="right") - 1, 0, nseg - 1)
        h = np.diff(self.knots)[seg]
        seg_len = self.cumulative[seg + 1] - self.cumulative[seg]
        sigma = sv - self.cumulative[seg]
        tau = np.clip(sigma / seg_len, 0.0, 1.0) * h
        for _ in range(60):
            speed = np.linalg.norm(_evaluate(self.coefficients, seg, tau, 1), axis=1)
            step = (_arc_length(self.coefficients, seg, tau) - sigma) / speed
            tau = np.clip(tau - step, 0.0, h)
            if np.all(np.abs(step) <= 1e-14 * h):
                return seg.astype(np.int64), tau
        raise RuntimeError(f"{self.source}: arc-length inversion did not converge")

    def position(self, s: npt.ArrayLike) -> FloatArray:
        """Positions r(s) on the spline, shape (n, 3)."""
        seg, tau = self.locate(s)
        return _evaluate(self.coefficients, seg, tau, 0)

    def frame(self, s: npt.ArrayLike) -> FloatArray:
        """Rotation-minimising frames, shape (n, 3, 3)."""
        seg, tau = self.locate(s)
        x = _evaluate(self.coefficients, seg, tau, 0)
        t = _evaluate(self.coefficients, seg, tau, 1)
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        h = np.diff(self.knots)[seg]
        k = np.clip(np.floor(tau / h * RMF_SUBSTEPS).astype(np.int64), 0, RMF_SUBSTEPS - 1)
        g = seg * RMF_SUBSTEPS + k
        r = _double_reflection(
            self.grid_position[g], self.grid_tangent[g], self.grid_normal[g], x, t
        )
        return _orthonormalise(r, t)


def _evaluate(coeffs: FloatArray, seg: IntArray, tau: FloatArray, derivative: int) -> FloatArray:
    """Spline value (derivative 0) or first derivative (1) at local parameters.

    Args:
        coeffs: segment coefficients, shape (N, 4, 3).
        seg: segment indices, shape (n,).
        tau: local parameters, shape (n,).
        derivative: 0 or 1.

    Returns:
        p_i(tau) or p_i'(tau), shape (n, 3).
    """
    c = coeffs[seg]
    tt = tau[:, None]
    if derivative == 0:
        return c[:, 0] + tt * (c[:, 1] + tt * (c[:, 2] + tt * c[:, 3]))
    return c[:, 1] + tt * (2.0 * c[:, 2] + tt * 3.0 * c[:, 3])


def _arc_length(coeffs: FloatArray, seg: npt.NDArray[np.int_], tau: FloatArray) -> FloatArray:
    """Arc length S_i(tau) = int_0^tau |p_i'(u)| du by Gauss-Legendre quadrature.

    Args:
        coeffs: segment coefficients, shape (N, 4, 3).
        seg: segment indices, shape (n,).
        tau: upper limits, shape (n,).

    Returns:
        Arc lengths, shape (n,).
    """
    u = 0.5 * tau[:, None] * (_GL_X[None, :] + 1.0)  # (n, q)
    c = coeffs[seg]  # (n, 4, 3)
    d = c[:, None, 1] + u[:, :, None] * (2.0 * c[:, None, 2] + 3.0 * u[:, :, None] * c[:, None, 3])
    speed = np.linalg.norm(d, axis=2)
    return 0.5 * tau * (speed @ _GL_W)


# --------------------------------------------------------------------------------------------
# Mesh files
# --------------------------------------------------------------------------------------------


def _read_msh(path: Path) -> tuple[FloatArray, list[list[int]]]:
    """Nodes and line elements of a gmsh MSH 4.1 ASCII file.

    Args:
        path: the file.

    Returns:
        Node coordinates, shape (M, 3), and line elements as lists of 0-based rows into
        them: [a, b] (type 1) or [a, mid, b] (type 8, stored end, end, midpoint).

    Raises:
        ValueError: not MSH 4.1 ASCII, malformed, or elements other than points and lines.
    """
    lines = [ln.strip() for ln in path.read_text(encoding="utf-8", errors="replace").splitlines()]
    sections: dict[str, list[str]] = {}
    i = 0
    while i < len(lines):
        ln = lines[i]
        if ln.startswith("$") and not ln.startswith("$End"):
            name = ln[1:]
            j = i + 1
            while j < len(lines) and lines[j] != f"$End{name}":
                j += 1
            if j == len(lines):
                raise ValueError(f"{path}: section ${name} has no $End{name}")
            sections.setdefault(name, lines[i + 1 : j])
            i = j + 1
        else:
            i += 1
    fmt = sections.get("MeshFormat")
    if not fmt:
        raise ValueError(f"{path}: not a gmsh MSH file (no $MeshFormat)")
    head = fmt[0].split()
    if len(head) < 2 or head[0] != "4.1" or head[1] != "0":
        raise ValueError(
            f"{path}: only gmsh MSH 4.1 ASCII is supported, got format {' '.join(head)!r}"
        )
    if "Nodes" not in sections or "Elements" not in sections:
        raise ValueError(f"{path}: needs $Nodes and $Elements sections")
    tags: list[int] = []
    coords: list[list[float]] = []
    elements: list[list[int]] = []
    bad_types: set[int] = set()
    try:
        body = sections["Nodes"]
        pos = 1
        for _ in range(int(body[0].split()[0])):
            count = int(body[pos].split()[3])
            pos += 1
            tags.extend(int(body[pos + k].split()[0]) for k in range(count))
            pos += count
            for k in range(count):  # x y z, then parametric coordinates if any
                xyz = body[pos + k].split()
                coords.append([float(xyz[0]), float(xyz[1]), float(xyz[2])])
            pos += count
        row = {tag: r for r, tag in enumerate(tags)}
        body = sections["Elements"]
        pos = 1
        for _ in range(int(body[0].split()[0])):
            etype, count = (int(v) for v in body[pos].split()[2:4])
            pos += 1
            block = [[int(v) for v in body[pos + k].split()[1:]] for k in range(count)]
            pos += count
            if etype == 1:
                elements.extend([row[e[0]], row[e[1]]] for e in block)
            elif etype == 8:
                elements.extend([row[e[0]], row[e[2]], row[e[1]]] for e in block)
            elif etype != 15:  # 15: points, ignored
                bad_types.add(etype)
    except (IndexError, KeyError, ValueError) as err:
        raise ValueError(f"{path}: malformed MSH 4.1 file ({type(err).__name__}: {err})") from err
    if bad_types:
        raise ValueError(
            f"{path}: element types {sorted(bad_types)} are not line elements "
            "(only types 1 and 8, and points 15, are allowed)"
        )
    return np.asarray(coords, dtype=np.float64).reshape(-1, 3), elements


def _local(tag: str) -> str:
    """XML tag without its namespace."""
    return tag.rsplit("}", 1)[-1]


def _xml_data(path: Path, item: ET.Element | None, what: str) -> list[float]:
    """Numbers of an inline XML ``DataItem``."""
    if item is None:
        raise ValueError(f"{path}: {what} has no DataItem")
    fmt = item.get("Format", "XML")
    if fmt.upper() != "XML":
        raise ValueError(f"{path}: {what} DataItem Format={fmt!r}; only inline XML is supported")
    try:
        return [float(v) for v in (item.text or "").split()]
    except ValueError as err:
        raise ValueError(f"{path}: {what} DataItem holds non-numeric data") from err


def _read_xdmf(path: Path) -> tuple[FloatArray, list[list[int]]]:
    """Nodes and line elements of an XDMF file with inline XML data.

    Supports one grid with ``Geometry`` of type XYZ (or XY) and ``Topology`` of type
    ``Polyline`` with ``NodesPerElement="2"`` (or ``Edge_3``: end, end, midpoint).

    Args:
        path: the file.

    Returns:
        Node coordinates, shape (M, 3), and line elements as lists of 0-based node rows.

    Raises:
        ValueError: unparsable XML, no grid, HDF5 data or unsupported topology/geometry.
    """
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as err:
        raise ValueError(f"{path}: not valid XML ({err})") from err
    grid = None
    for el in root.iter():
        if _local(el.tag) == "Grid" and any(_local(c.tag) == "Topology" for c in el):
            grid = el
            break
    if grid is None:
        raise ValueError(f"{path}: no Grid with a Topology")
    topo = next(c for c in grid if _local(c.tag) == "Topology")
    geom = next((c for c in grid if _local(c.tag) == "Geometry"), None)
    if geom is None:
        raise ValueError(f"{path}: Grid has no Geometry")

    def item(el: ET.Element) -> ET.Element | None:
        return next((c for c in el if _local(c.tag) == "DataItem"), None)

    gtype = geom.get("GeometryType", geom.get("Type", "XYZ")).upper()
    if gtype not in ("XYZ", "XY"):
        raise ValueError(f"{path}: GeometryType {gtype!r} not supported (XYZ or XY)")
    values = np.asarray(_xml_data(path, item(geom), "Geometry"), dtype=np.float64)
    dim = len(gtype)
    if values.size % dim:
        raise ValueError(f"{path}: Geometry size {values.size} is not a multiple of {dim}")
    xyz = values.reshape(-1, dim)
    if dim == 2:
        xyz = np.column_stack([xyz, np.zeros(xyz.shape[0])])

    ttype = topo.get("TopologyType", topo.get("Type", "")).lower()
    npe = topo.get("NodesPerElement")
    if ttype == "polyline" and (npe is None or npe.strip() == "2"):
        per = 2
    elif ttype == "edge_3":
        per = 3
    else:
        raise ValueError(
            f"{path}: Topology {ttype!r} (NodesPerElement={npe}) not supported; "
            'use Polyline with NodesPerElement="2"'
        )
    conn_f = np.asarray(_xml_data(path, item(topo), "Topology"), dtype=np.float64)
    if conn_f.size % per or np.any(conn_f != np.round(conn_f)):
        raise ValueError(f"{path}: Topology data is not {per} integer node indices per element")
    conn = conn_f.astype(np.int64).reshape(-1, per)
    if conn.size and (conn.min() < 0 or conn.max() >= xyz.shape[0]):
        raise ValueError(f"{path}: Topology refers to nodes outside the Geometry")
    if per == 2:
        elements = [[int(a), int(b)] for a, b in conn]
    else:
        elements = [[int(a), int(m), int(b)] for a, b, m in conn]
    return xyz, elements


def _order_chain(coords: FloatArray, elements: list[list[int]], path: Path) -> FloatArray:
    """Order line elements into one chain.

    Args:
        coords: node coordinates, shape (M, 3).
        elements: node rows [a, (mid,) b] of each line element.
        path: the file (for messages).

    Returns:
        The chain's node coordinates from one end to the other (midpoints included),
        shape (K, 3).

    Raises:
        ValueError: no elements, or elements that branch, form a loop or are disconnected.
    """
    if not elements:
        raise ValueError(f"{path}: no line elements")
    adjacency: dict[int, list[int]] = {}
    for k, e in enumerate(elements):
        if e[0] == e[-1]:
            raise ValueError(f"{path}: a line element starts and ends at the same node")
        adjacency.setdefault(e[0], []).append(k)
        adjacency.setdefault(e[-1], []).append(k)
    branch = [n for n, ks in adjacency.items() if len(ks) > 2]
    if branch:
        raise ValueError(
            f"{path}: the line elements branch at node {tuple(coords[branch[0]].tolist())}"
        )
    ends = [n for n, ks in adjacency.items() if len(ks) == 1]
    if not ends:
        raise ValueError(f"{path}: the line elements form a closed loop")
    if len(ends) > 2:
        raise ValueError(f"{path}: the line elements are disconnected ({len(ends) // 2} chains)")
    order: list[int] = [ends[0]]
    used = np.zeros(len(elements), dtype=bool)
    node = ends[0]
    while True:
        nxt = [k for k in adjacency[node] if not used[k]]
        if not nxt:
            break
        k = nxt[0]
        used[k] = True
        e = elements[k]
        seq = e[1:] if e[0] == node else e[-2::-1]
        order.extend(seq)
        node = order[-1]
    if not used.all():
        raise ValueError(f"{path}: the line elements are disconnected (a separate loop)")
    return coords[np.asarray(order)]


def read_chain(path: Path | str) -> FloatArray:
    """Ordered nodes of the chain of line elements in a mesh file.

    Args:
        path: a gmsh ``.msh`` (MSH 4.1 ASCII) or ``.xdmf``/``.xmf`` (inline XML) file.

    Returns:
        Node coordinates from one chain end to the other, shape (K, 3).

    Raises:
        ValueError: unknown format, unreadable or malformed file, or elements that do not
            form one open chain; the message names the file.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    try:
        if suffix == ".msh":
            coords, elements = _read_msh(p)
        elif suffix in (".xdmf", ".xmf"):
            coords, elements = _read_xdmf(p)
        else:
            raise ValueError(
                f"{p}: unknown centreline mesh format {suffix or '(no suffix)'!r}; "
                "use gmsh .msh (4.1 ASCII) or .xdmf"
            )
    except OSError as err:
        raise ValueError(f"{p}: cannot read ({err.strerror or err})") from err
    return _order_chain(coords, elements, p)


# --------------------------------------------------------------------------------------------
# Dispatch
# --------------------------------------------------------------------------------------------


def _straight(beam: Beam) -> Straight:
    assert beam.end is not None
    a = np.asarray(beam.start, dtype=np.float64)
    b = np.asarray(beam.end, dtype=np.float64)
    length = float(np.linalg.norm(b - a))
    if not math.isfinite(length) or length == 0.0:
        raise SceneError(f"beam {beam.name!r}: start and end must be distinct finite points")
    return Straight(
        length=length, start=a, frame0=_start_frame(beam.name, beam.normal, (b - a) / length)
    )


def _arc(beam: Beam) -> CircularArc:
    arc = beam.arc
    assert arc is not None
    if not (math.isfinite(arc.radius) and arc.radius > 0.0):
        raise SceneError(f"beam {beam.name!r}: arc radius must be positive, got {arc.radius}")
    if not (math.isfinite(arc.angle) and arc.angle > 0.0):
        raise SceneError(f"beam {beam.name!r}: arc angle must be positive, got {arc.angle}")
    t0 = _unit(arc.direction, f"beam {beam.name!r}: arc direction")
    a = _unit(arc.axis, f"beam {beam.name!r}: arc axis")
    if abs(float(np.dot(a, t0))) > 1e-8:
        raise SceneError(f"beam {beam.name!r}: arc axis must be orthogonal to its direction")
    a = a - np.dot(a, t0) * t0
    a /= np.linalg.norm(a)
    n0 = np.cross(a, t0)
    start = np.asarray(beam.start, dtype=np.float64)
    return CircularArc(
        length=arc.radius * math.radians(arc.angle),
        centre=start + arc.radius * n0,
        radius=float(arc.radius),
        axis=a,
        tangent0=t0,
        normal0=n0,
        frame0=_start_frame(beam.name, beam.normal, t0),
    )


def _mesh_curve(beam: Beam) -> SplineCurve:
    assert beam.mesh is not None
    path = Path(beam.mesh)
    try:
        chain = read_chain(path)
    except ValueError as err:
        raise SceneError(f"beam {beam.name!r}: {err}") from err
    start = np.asarray(beam.start, dtype=np.float64)
    size = float(np.linalg.norm(chain.max(axis=0) - chain.min(axis=0)))
    gap = np.linalg.norm(chain[[0, -1]] - start[None, :], axis=1)
    tol = START_TOLERANCE * max(size, float(np.linalg.norm(start)))
    if gap.min() > tol:
        raise SceneError(
            f"beam {beam.name!r}: start {beam.start} is not at an end of the centreline in "
            f"{path} (chain ends {tuple(chain[0].tolist())} and {tuple(chain[-1].tolist())})"
        )
    if gap[1] < gap[0]:
        chain = chain[::-1].copy()
    return SplineCurve.through(chain, normal=beam.normal, name=beam.name, source=str(path))


def centreline(beam: Beam) -> Centreline:
    """The reference centreline of a beam.

    Args:
        beam: a beam with exactly one of ``end`` (straight), ``arc`` or ``mesh`` set.

    Returns:
        A :class:`Straight`, :class:`CircularArc` or :class:`SplineCurve`.

    Raises:
        SceneError: (a ``ValueError``) naming the beam, for inconsistent geometry or an
            unreadable mesh file.
    """
    given = [k for k in ("end", "arc", "mesh") if getattr(beam, k) is not None]
    if len(given) != 1:
        raise SceneError(
            f"beam {beam.name!r}: exactly one of end, arc or mesh must be given, got "
            f"{given or 'none'}"
        )
    if beam.mesh is not None:  # (not kept: the file may change)
        return _mesh_curve(beam)
    kept = _CURVES.get(id(beam))
    if kept is not None and kept[0]() is beam:
        return kept[1]
    curve = _straight(beam) if beam.end is not None else _arc(beam)
    for value in vars(curve).values():  # (shared from now on: read-only)
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    key = id(beam)
    _CURVES[key] = (weakref.ref(beam, lambda _: _CURVES.pop(key, None)), curve)
    return curve


#: The straight and arc centrelines made, by the beam (alive) they were made of: the planar
#: check and the mesh both need every beam's (``bench_setup.py --chain 1000``: the mesh
#: phase 90-95 ms before, 60-69 ms since).
_CURVES: dict[int, tuple[weakref.ref[Beam], Centreline]] = {}


# --------------------------------------------------------------------------------------------
# Quaternions
# --------------------------------------------------------------------------------------------


def quaternion_to_matrix(q: npt.ArrayLike) -> FloatArray:
    """Rotation matrices of (not necessarily unit) quaternions.

    R = ((q0^2 - qv.qv) I + 2 qv qv^T + 2 q0 [qv]x) / |q|^2 with qv = (q1, q2, q3).

    Args:
        q: quaternions (q0, q1, q2, q3), shape (n, 4).

    Returns:
        Rotation matrices, shape (n, 3, 3).
    """
    qa = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    q0 = qa[:, 0]
    qv = qa[:, 1:]
    nrm2 = np.einsum("ij,ij->i", qa, qa)
    skew = np.zeros((qa.shape[0], 3, 3))
    skew[:, 0, 1] = -qv[:, 2]
    skew[:, 0, 2] = qv[:, 1]
    skew[:, 1, 0] = qv[:, 2]
    skew[:, 1, 2] = -qv[:, 0]
    skew[:, 2, 0] = -qv[:, 1]
    skew[:, 2, 1] = qv[:, 0]
    r = (
        (q0**2 - np.einsum("ij,ij->i", qv, qv))[:, None, None] * np.eye(3)
        + 2.0 * np.einsum("ij,ik->ijk", qv, qv)
        + 2.0 * q0[:, None, None] * skew
    )
    return r / nrm2[:, None, None]


#: Below this many rows one sequence is aligned a row at a time (fewer numpy calls).
_ROW_AT_A_TIME = 64


def frame_to_quaternion(
    frames: npt.ArrayLike, starts: npt.ArrayLike | None = None
) -> FloatArray:
    """Unit quaternions of rotation matrices by Shepperd's method, sign-aligned.

    Of 4 q0^2 = 1 + tr R, 4 q_i^2 = 1 + 2 R_ii - tr R (i = 1, 2, 3) the largest is taken with
    a square root and the other components follow from the off-diagonal sums/differences,
    e.g. 4 q0 q1 = R_32 - R_23, 4 q1 q2 = R_12 + R_21; this is accurate for all rotations,
    including half turns. The first row has q0 >= 0, and each following row is negated if
    needed so that q_i . q_{i-1} >= 0 (interpolating neighbours never passes near zero).

    Args:
        frames: rotation matrices, shape (n, 3, 3).
        starts: the first rows of sequences aligned each on its own (the frames of many
            beams in one call), increasing; ``None``: one sequence, ``[0]``.

    Returns:
        Unit quaternions (q0, q1, q2, q3), shape (n, 4), with R(q) = frames.
    """
    r = np.asarray(frames, dtype=np.float64).reshape(-1, 3, 3)
    tr = np.trace(r, axis1=1, axis2=2)
    diag = np.diagonal(r, axis1=1, axis2=2)
    cand = np.column_stack([tr, diag])  # pick the largest of tr, R11, R22, R33
    pick = np.argmax(cand, axis=1)
    q = np.zeros((r.shape[0], 4))
    d32 = r[:, 2, 1] - r[:, 1, 2]
    d13 = r[:, 0, 2] - r[:, 2, 0]
    d21 = r[:, 1, 0] - r[:, 0, 1]
    s12 = r[:, 0, 1] + r[:, 1, 0]
    s13 = r[:, 0, 2] + r[:, 2, 0]
    s23 = r[:, 1, 2] + r[:, 2, 1]
    m = pick == 0
    if m.any():
        w = 2.0 * np.sqrt(np.maximum(1.0 + tr[m], 0.0))  # 4 q0
        q[m] = np.column_stack([0.25 * w, d32[m] / w, d13[m] / w, d21[m] / w])
    m = pick == 1
    if m.any():
        w = 2.0 * np.sqrt(np.maximum(1.0 + 2.0 * diag[m, 0] - tr[m], 0.0))  # 4 q1
        q[m] = np.column_stack([d32[m] / w, 0.25 * w, s12[m] / w, s13[m] / w])
    m = pick == 2
    if m.any():
        w = 2.0 * np.sqrt(np.maximum(1.0 + 2.0 * diag[m, 1] - tr[m], 0.0))  # 4 q2
        q[m] = np.column_stack([d13[m] / w, s12[m] / w, 0.25 * w, s23[m] / w])
    m = pick == 3
    if m.any():
        w = 2.0 * np.sqrt(np.maximum(1.0 + 2.0 * diag[m, 2] - tr[m], 0.0))  # 4 q3
        q[m] = np.column_stack([d21[m] / w, s13[m] / w, s23[m] / w, 0.25 * w])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    if starts is None and q.shape[0] < _ROW_AT_A_TIME:  # (fewer numpy calls)
        if q.shape[0] and q[0, 0] < 0.0:
            q[0] = -q[0]
        for i in range(1, q.shape[0]):
            if np.dot(q[i], q[i - 1]) < 0.0:
                q[i] = -q[i]
        return q
    first = np.zeros(1, dtype=np.intp) if starts is None else np.asarray(starts, dtype=np.intp)
    first = first[first < q.shape[0]]
    q[first] *= np.where(q[first, 0] < 0.0, -1.0, 1.0)[:, None]
    # Row i is negated when its product with row i - 1, as that one was left, is negative.
    # With d_i = q_i . q_{i-1} of the rows as computed, the sign of row i is that of row
    # i - 1 times the sign of d_i, and + for d_i = 0 or a first row: running products of
    # sign(d_i), restarted there (the rows negated a row at a time, the same ones).
    if q.shape[0] > 1:
        d = np.concatenate([[0.0], np.einsum("ij,ij->i", q[1:], q[:-1])])
        restart = d == 0.0
        restart[first] = True
        product = np.cumprod(np.where(d < 0.0, -1.0, 1.0) * ~restart + restart)
        at = np.flatnonzero(restart)
        last = at[np.searchsorted(at, np.arange(q.shape[0]), side="right") - 1]
        q *= (product * product[last])[:, None]
    return q
