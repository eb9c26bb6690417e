"""Weighted 2D rigid alignment (Kabsch / Umeyama without scale), batched over epochs.

One routine for every rigid fit in the project: the localizer's gauge -> common frame
tracking, and the evaluation's per-epoch alignment onto truth and its lever-arm fit.

For point sets ``a`` (source) and ``b`` (target) with weights ``w`` >= 0, the proper
rotation minimizing ``sum_n w_n |R (a_n - ma) - (b_n - mb)|^2`` (``ma``, ``mb`` the
weighted centroids) has the closed form ``phi = atan2(S, C)`` with
``S = sum w (ax by - ay bx)``, ``C = sum w (ax bx + ay by)`` on the centred points; the
translation is ``mb - R ma``.  With reflection allowed the source is also mirrored
(``y -> -y``) and the better of the two fits is kept (a strict improvement is needed to
take the mirror), which is the best orthogonal map, as an SVD would give.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["RigidAlignment2D", "rotation_2d", "weighted_kabsch_2d"]

FloatArray = npt.NDArray[np.float64]
_MIRROR = np.array([1.0, -1.0])


def rotation_2d(theta_rad: npt.ArrayLike) -> FloatArray:
    """Rotation matrices ``(..., 2, 2)`` of the angles ``theta_rad`` ``(...)``."""
    th = np.asarray(theta_rad, dtype=float)
    c, s = np.cos(th), np.sin(th)
    out: FloatArray = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    return out


@dataclass(frozen=True, eq=False)
class RigidAlignment2D:
    """``b ~ a @ rotation.T + translation`` per batch element.

    Shapes for a batch ``(...)`` of ``N`` points: ``rotation`` ``(..., 2, 2)`` (det -1 when
    ``reflected``), ``translation`` ``(..., 2)``, ``reflected`` ``(...)``, ``angle_rad``
    ``(...)`` the rotation angle applied after the optional mirror, ``residuals_m``
    ``(..., N, 2)`` the vectors ``aligned a - b`` (unweighted; every point, weight 0 too),
    ``sse`` ``(...)`` the weighted sum of squared residuals.
    """

    rotation: FloatArray
    translation: FloatArray
    reflected: npt.NDArray[np.bool_]
    angle_rad: FloatArray
    residuals_m: FloatArray
    sse: FloatArray

    @property
    def errors_m(self) -> FloatArray:
        """Per-point residual norm ``(..., N)``."""
        out: FloatArray = np.linalg.norm(self.residuals_m, axis=-1)
        return out

    def apply(self, p: npt.ArrayLike) -> FloatArray:
        """Map points ``(..., M, 2)`` of the source frame into the target frame."""
        q = np.asarray(p, dtype=float)
        out: FloatArray = np.einsum("...ij,...nj->...ni", self.rotation, q) \
            + self.translation[..., None, :]
        return out


def weighted_kabsch_2d(
    source_xy: npt.ArrayLike, target_xy: npt.ArrayLike, weights: npt.ArrayLike | None = None,
    *, allow_reflection: bool | npt.ArrayLike = False,
) -> RigidAlignment2D:
    """Least-squares rigid map source -> target, closed form (see the module docstring).

    ``source_xy``, ``target_xy``: ``(..., N, 2)``; ``weights``: ``(..., N)`` (default 1);
    ``allow_reflection``: one flag or one per batch element.  Points of weight 0 do not
    influence the fit; a batch element whose weights sum to 0 gives NaN.
    """
    a = np.asarray(source_xy, dtype=float)
    b = np.asarray(target_xy, dtype=float)
    if a.shape != b.shape or a.ndim < 2 or a.shape[-1] != 2:
        raise ValueError("weighted_kabsch_2d needs source and target of one shape (..., N, 2)")
    w = np.ones(a.shape[:-1]) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != a.shape[:-1]:
        raise ValueError("weighted_kabsch_2d: one weight per point")
    batch = a.shape[:-2]
    refl_ok = np.broadcast_to(np.asarray(allow_reflection, dtype=bool), batch)
    sw = w.sum(axis=-1)[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        ma = (w[..., None] * a).sum(axis=-2) / sw
        mb = (w[..., None] * b).sum(axis=-2) / sw
    bc = b - mb[..., None, :]
    best: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None
    reflected = np.zeros(batch, dtype=bool)
    for mirror in (False, True):
        if mirror and not np.any(refl_ok):
            break
        m = _MIRROR if mirror else np.ones(2)
        ac = (a - ma[..., None, :]) * m
        s = np.sum(w * (ac[..., 0] * bc[..., 1] - ac[..., 1] * bc[..., 0]), axis=-1)
        c = np.sum(w * (ac[..., 0] * bc[..., 0] + ac[..., 1] * bc[..., 1]), axis=-1)
        phi = np.arctan2(s, c)
        rot = rotation_2d(phi)
        res = np.einsum("...ij,...nj->...ni", rot, ac) - bc
        sse = np.sum(w * np.sum(res**2, axis=-1), axis=-1)
        rot_full = rot * m   # rot @ diag(m): the mirror first, then the rotation
        if best is None:
            best = (rot_full, phi, res, sse)
            continue
        take = (sse < best[3]) & refl_ok
        best = (np.where(take[..., None, None], rot_full, best[0]),
                np.where(take, phi, best[1]),
                np.where(take[..., None, None], res, best[2]),
                np.where(take, sse, best[3]))
        reflected = take
    assert best is not None
    rotation, angle, residuals, sse = best
    translation = mb - np.einsum("...ij,...j->...i", rotation, ma)
    return RigidAlignment2D(rotation=np.asarray(rotation), translation=np.asarray(translation),
                            reflected=np.asarray(reflected, dtype=bool),
                            angle_rad=np.asarray(angle), residuals_m=np.asarray(residuals),
                            sse=np.asarray(sse))
