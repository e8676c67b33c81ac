"""Cable models: how the unstrained (encoder) length follows from the elongated length.

Massless cables, paper §3. ``RigidCable`` is the limit ``E0 A0 -> inf`` of ``ElasticCable``.
``SaggingCable`` is a heavy elastic cable (the elastic catenary, :mod:`cdpr_fk.model.sag`): its
unstrained length depends on the force ``(H, V)`` at the platform, not on one tension, and a
robot with it is solved by the sag model (:mod:`cdpr_fk.model.sag_evaluation`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from .shapes import broadcast_shapes

__all__ = ["CableModel", "RigidCable", "ElasticCable", "SaggingCable"]

ArrayLike = float | Sequence[float] | torch.Tensor


class CableModel:
    """Interface of a cable model, used by :class:`cdpr_fk.CableRobot`.

    A model maps elongated lengths ``l_e`` (..., m) [m] and tensions ``t`` (..., m) [N] to the
    unstrained lengths ``l_a`` (..., m) [m] and gives the two partial derivatives of that map.
    """

    def bind(self, num_cables: int, dtype: torch.dtype, device: torch.device) -> CableModel:
        """Return a copy whose parameters are ``(m,)`` tensors of ``dtype`` on ``device``."""
        raise NotImplementedError

    def unstrained(self, elongated: torch.Tensor, tensions: torch.Tensor) -> torch.Tensor:
        """Unstrained lengths ``l_a`` (..., m) [m] (eq. 3 / eq. 23)."""
        raise NotImplementedError

    def derivatives(
        self, elongated: torch.Tensor, tensions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(d l_a / d l_e, d l_a / d t)``, each (..., m) (the map is diagonal per cable)."""
        raise NotImplementedError

    def stiffness(self) -> torch.Tensor | None:
        """Axial stiffness ``E0 A0`` (m,) [N], or ``None`` for an inextensible cable."""
        raise NotImplementedError


class RigidCable(CableModel):
    """Inextensible massless cable: ``l_a = l_e`` (the limit ``E0 A0 -> inf`` of eq. 3)."""

    def bind(self, num_cables: int, dtype: torch.dtype, device: torch.device) -> RigidCable:
        return self

    def unstrained(self, elongated: torch.Tensor, tensions: torch.Tensor) -> torch.Tensor:
        return elongated + 0.0 * tensions

    def derivatives(self, elongated, tensions):
        shape = broadcast_shapes(elongated.shape, tensions.shape)
        one = torch.ones(shape, dtype=elongated.dtype, device=elongated.device)
        return one, torch.zeros_like(one)

    def stiffness(self) -> None:
        return None

    def __repr__(self) -> str:
        return "RigidCable()"


def _as_positive(name: str, value: ArrayLike, allow_zero: bool = False) -> torch.Tensor:
    flat = value if isinstance(value, (list, tuple)) else [value]
    if any(isinstance(v, (str, bytes, bool)) for v in flat):
        raise ValueError(f"{name} must be a number or one number per cable, got {value!r}")
    try:
        t = torch.as_tensor(value, dtype=torch.float64)
    except (TypeError, ValueError, RuntimeError) as exc:
        raise ValueError(f"{name} must be a number or one number per cable: {exc}") from None
    if t.ndim > 1:
        raise ValueError(
            f"{name} must be a scalar or a per-cable vector, got shape {tuple(t.shape)}"
        )
    if not torch.isfinite(t).all():
        raise ValueError(f"{name} must be finite, got {t.tolist()}")
    bad = (t < 0) if allow_zero else (t <= 0)
    if bad.any():
        sign = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {sign}, got {t.tolist()}")
    return t


class ElasticCable(CableModel):
    """Massless linear-elastic cable (Hooke's law), paper eq. 2, 3 and 23.

    .. math::
        \\Delta\\ell = t \\ell_a / (E_0 A_0), \\qquad
        \\ell_a = \\frac{\\ell_e - t H / (E_0 A_0)}{1 + t / (E_0 A_0)}

    with ``A0 = pi d0^2 / 4`` and ``H`` the drum-to-exit length of eq. 23 (``H = 0`` gives eq. 3).

    Args:
        youngs_modulus: ``E0`` [Pa], scalar or per cable ``(m,)``; > 0.
        diameter: ``d0`` [m], scalar or ``(m,)``; > 0.
        drum_length: ``H`` [m], scalar or ``(m,)``; >= 0 (default 0).
        axial_stiffness: ``E0 A0`` [N], scalar or ``(m,)``, > 0, instead of ``youngs_modulus``
            and ``diameter`` (a measured or calibrated stiffness: only ``E0 A0`` enters the
            model).

    Example:
        >>> ElasticCable(45e9, 0.7e-3)   # the paper's cables, E0 A0 ≈ 17.3 kN
        >>> ElasticCable(axial_stiffness=17.3e3)   # the same
    """

    def __init__(
        self,
        youngs_modulus: ArrayLike | None = None,
        diameter: ArrayLike | None = None,
        drum_length: ArrayLike = 0.0,
        axial_stiffness: ArrayLike | None = None,
    ):
        given = (youngs_modulus is not None, diameter is not None, axial_stiffness is not None)
        if given not in ((True, True, False), (False, False, True)):
            raise ValueError(
                "ElasticCable needs youngs_modulus and diameter, or axial_stiffness (E0 A0 [N])"
                " instead of both"
            )
        if axial_stiffness is None:
            self.youngs_modulus = _as_positive("youngs_modulus", youngs_modulus)
            self.diameter = _as_positive("diameter", diameter)
            self.axial_stiffness = None
        else:
            self.youngs_modulus = self.diameter = None
            self.axial_stiffness = _as_positive("axial_stiffness", axial_stiffness)
        self.drum_length = _as_positive("drum_length", drum_length, allow_zero=True)
        self._compliance: torch.Tensor | None = None
        self._drum: torch.Tensor | None = None

    def bind(self, num_cables: int, dtype: torch.dtype, device: torch.device) -> ElasticCable:
        for name in ("youngs_modulus", "diameter", "axial_stiffness", "drum_length"):
            value = getattr(self, name)
            if value is not None and value.ndim == 1 and value.shape[0] != num_cables:
                raise ValueError(
                    f"{name} has {value.shape[0]} values but the robot has {num_cables} cables"
                )
        bound = ElasticCable.__new__(ElasticCable)
        bound.youngs_modulus = self.youngs_modulus
        bound.diameter = self.diameter
        bound.axial_stiffness = self.axial_stiffness
        bound.drum_length = self.drum_length
        ea = self.axial_stiffness
        if ea is None:
            ea = self.youngs_modulus * math.pi * self.diameter**2 / 4.0
        bound._compliance = (1.0 / ea).expand(num_cables).to(dtype=dtype, device=device).clone()
        bound._drum = self.drum_length.expand(num_cables).to(dtype=dtype, device=device).clone()
        return bound

    def _bound(self) -> tuple[torch.Tensor, torch.Tensor]:
        if self._compliance is None:
            raise RuntimeError("ElasticCable is used before CableRobot bound it to its cables")
        return self._compliance, self._drum

    @property
    def cross_section(self) -> torch.Tensor | None:
        """``A0 = pi d0^2 / 4`` [m^2], scalar or ``(m,)`` (``None`` for a cable given by its
        ``axial_stiffness``)."""
        return None if self.diameter is None else math.pi * self.diameter**2 / 4.0

    def stiffness(self) -> torch.Tensor:
        k, _ = self._bound()
        return 1.0 / k

    def unstrained(self, elongated: torch.Tensor, tensions: torch.Tensor) -> torch.Tensor:
        k, h = self._bound()
        kt = k * tensions
        return (elongated - kt * h) / (1.0 + kt)

    def derivatives(self, elongated, tensions):
        k, h = self._bound()
        inv = 1.0 / (1.0 + k * tensions)
        d_l = inv.expand(broadcast_shapes(elongated.shape, tensions.shape))
        d_t = -k * (h + elongated) * inv * inv
        return d_l, d_t

    def __repr__(self) -> str:
        if self.axial_stiffness is not None:
            return (
                f"ElasticCable(axial_stiffness={self.axial_stiffness.tolist()}, "
                f"drum_length={self.drum_length.tolist()})"
            )
        return (
            f"ElasticCable(youngs_modulus={self.youngs_modulus.tolist()}, "
            f"diameter={self.diameter.tolist()}, drum_length={self.drum_length.tolist()})"
        )


class SaggingCable(CableModel):
    """Heavy linear-elastic cable: the elastic catenary (Irvine), :mod:`cdpr_fk.model.sag`.

    Each cable hangs in the vertical plane through its exit point and its platform anchor; the
    force on the platform is along the cable's tangent there: ``H`` horizontal toward the exit,
    ``V`` up (the unknowns of the sag model, :mod:`cdpr_fk.model.sag_evaluation`). The weight per
    unstrained length is ``w = linear_density * g`` with the robot's ``gravity``; ``E0 A0`` as
    :class:`ElasticCable`. As ``linear_density -> 0`` the model is the elastic straight cable.

    Args:
        youngs_modulus: ``E0`` [Pa], scalar or per cable ``(m,)``; > 0.
        diameter: ``d0`` [m], scalar or ``(m,)``; > 0.
        linear_density: mass per unstrained length [kg/m] (not N/m), scalar or ``(m,)``; >= 0.
        drum_length: drum-to-exit length [m] (eq. 23), scalar or ``(m,)``; >= 0 (default 0):
            that part is straight and pulled by the tension at the exit of a cable of the
            measured length, ``T_d = |(H, V + w L0)|``, so that the hanging part's unstrained
            length is ``L0 + c T_d H_d / (1 + c T_d)`` (eq. 23 at ``w = 0``).
        axial_stiffness: ``E0 A0`` [N], scalar or ``(m,)``, > 0, instead of ``youngs_modulus``
            and ``diameter``.

    Example:
        >>> SaggingCable(1.77e9, 0.014, 0.198)   # EXPO2015's cables: E A = 272 kN, 0.198 kg/m
    """

    def __init__(
        self,
        youngs_modulus: ArrayLike | None = None,
        diameter: ArrayLike | None = None,
        linear_density: ArrayLike | None = None,
        drum_length: ArrayLike = 0.0,
        axial_stiffness: ArrayLike | None = None,
    ):
        if linear_density is None:
            raise ValueError("SaggingCable needs linear_density [kg/m] (mass per unstrained metre)")
        self._elastic = ElasticCable(youngs_modulus, diameter, drum_length, axial_stiffness)
        self.linear_density = _as_positive("linear_density", linear_density, allow_zero=True)
        self._density: torch.Tensor | None = None

    youngs_modulus = property(lambda self: self._elastic.youngs_modulus)
    diameter = property(lambda self: self._elastic.diameter)
    axial_stiffness = property(lambda self: self._elastic.axial_stiffness)
    drum_length = property(lambda self: self._elastic.drum_length)
    cross_section = property(lambda self: self._elastic.cross_section)

    def bind(self, num_cables: int, dtype: torch.dtype, device: torch.device) -> SaggingCable:
        d = self.linear_density
        if d.ndim == 1 and d.shape[0] != num_cables:
            raise ValueError(
                f"linear_density has {d.shape[0]} values but the robot has {num_cables} cables"
            )
        bound = SaggingCable.__new__(SaggingCable)
        bound._elastic = self._elastic.bind(num_cables, dtype, device)
        bound.linear_density = d
        bound._density = d.expand(num_cables).to(dtype=dtype, device=device).clone()
        return bound

    def _bound(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if self._density is None:
            raise RuntimeError("SaggingCable is used before CableRobot bound it to its cables")
        k, h = self._elastic._bound()
        return k, h, self._density

    def compliance(self) -> torch.Tensor:
        """``1 / (E0 A0)`` (m,) [1/N]."""
        return self._bound()[0]

    def drum(self) -> torch.Tensor:
        """Drum-to-exit lengths ``H_d`` (m,) [m]."""
        return self._bound()[1]

    def weight_per_length(self, gravity: float) -> torch.Tensor:
        """``w = linear_density * g`` (m,) [N/m] with the robot's ``gravity`` [m/s^2]."""
        return self._bound()[2] * gravity

    def stiffness(self) -> torch.Tensor:
        return 1.0 / self.compliance()

    def unstrained(self, elongated: torch.Tensor, tensions: torch.Tensor) -> torch.Tensor:
        raise ValueError(_NOT_STRAIGHT)

    def derivatives(self, elongated, tensions):
        raise ValueError(_NOT_STRAIGHT)

    def __repr__(self) -> str:
        inner = repr(self._elastic)[len("ElasticCable(") : -1]
        return f"SaggingCable({inner}, linear_density={self.linear_density.tolist()})"


_NOT_STRAIGHT = (
    "SaggingCable: a sagging cable's unstrained length depends on the force (H, V) at the"
    " platform, not on one tension along a straight cable; this code path uses the straight"
    " cable model (use cdpr_fk.model.sag_evaluation: sag_inverse_kinematics, the sag FKObjective)"
)
