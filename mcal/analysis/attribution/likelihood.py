"""The likelihood of a unit's measurement given the tilt, with the unit's coefficients
integrated out under the spike-and-slab prior (DESIGN §2.7-2.8).

For fixed tilt θ the data are linear in the true coefficients. Per accelerometer i, with
``x_i = (k0_i, K_i0, K_i1, K_i2)`` in output form::

    y_i = D(θ) x_i + e_i,        e_i ~ N(0, S)

Coefficient data (the 12 fitted coefficients): ``y_i = (k̂0_i, K̂_i0, K̂_i1, K̂_i2)``,
``D(θ) = [e_0 | F(θ)]`` (4×4, F the least-squares image of the specific forces, see
:mod:`mcal.physics.model`), ``S = σ²(AᵀA)⁻¹ + σ_d²(HD)(HD)ᵀ`` (quantisation adds q²/12 to σ²,
Sheppard's correction). Raw per-position outputs: ``y_i`` = the P outputs, ``D(θ) =
[1, f_p(θ)]`` (P×4), ``S = σ² I + σ_d² DDᵀ``. In the body convention ``D = diag(1, R)``.

The prior is linear around the reference, ``x_i = x_ref,i + J_i δ_i`` with δ_i the
config-form offsets, and under change pattern z (which of the four coefficients changed)
``δ_i ~ N(0, Σ_z)``, Σ_z diagonal. With the whitened ``G = L_S⁻¹ D J``, ``r = L_S⁻¹(y − D x_ref)``,
``A = GᵀG``, ``b = Gᵀr``, ``q = rᵀr`` (Woodbury and the matrix determinant lemma)::

    log N(y_i; D x_ref, D J Σ_z Jᵀ Dᵀ + S)
        = −½ [q − bᵀ(A + Σ_z⁻¹)⁻¹b + log|S| + log|Σ_z| + log|A + Σ_z⁻¹| + m log 2π]

so each of the 16 patterns costs one 4×4 Cholesky factorisation, and the conditional
posterior of δ_i is ``N((A + Σ_z⁻¹)⁻¹ b, (A + Σ_z⁻¹)⁻¹)``. The marginal over patterns is
``log Σ_z π(z) N_z``; the three accelerometers are independent given θ.

With the scale-free slab (:mod:`.slab`, the default) a changed coefficient j first gets a
flat prior (Σ_z⁻¹ has 0 in its place and log|Σ_z| omits it, the integral gaining (2π)^½), and
its slab enters as ``log g(μ_j, P_jj)``, the slab's density averaged over the flat-prior
posterior N(μ, P) = N((A + Σ_z⁻¹)⁻¹ b, (A + Σ_z⁻¹)⁻¹) — exact for one changed coefficient
per accelerometer, the product of the one-dimensional g for several. The conditional
posterior drawn from is then that flat-prior normal (a changed coefficient's slab is far
wider than what its data leave open; :mod:`.slab`).

Kernels: the pattern sums (the 16 factorisations per tilt and accelerometer, and the slab's
expected densities) run in numpy, or compiled in one pass with ``pip install 'mcal[fast]'``
(:mod:`._numba_terms`, :func:`resolve_kernel`): the same operations in the same order, agreeing
to about 1e-15 relative (the C library's log, exp and erf against numpy's and scipy's), 6-10×
less time a tilt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ... import runtime
from ...engine.kernel import installed
from ...errors import ConfigError, MissingExtra, require_extra
from ...physics.coefficients import convert
from ...physics.model import CONVENTIONS
from ...physics.rotations import rotation_soa
from ...physics.schemes import Scheme
from . import slab
from .priors import PATTERNS, UnitPrior, from_blocks, to_blocks

ARCSEC = np.pi / 648000.0
_LOG2PI = np.log(2.0 * np.pi)
#: Tilts per vectorised evaluation of many pattern terms (the importance draws): the
#: [n, 3, 16] temporaries then stay in the CPU cache (5.5 µs per tilt at 256, 10 µs at 4096,
#: measured here). Every row is computed on its own: the terms do not depend on the batching.
BATCH = 256


# --- 4 × 4 symmetric positive definite systems, vectorised over a batch ---------------------


def cholesky4(M) -> list:
    """Lower Cholesky factor of a batch of symmetric positive definite 4 × 4
    matrices. Element formulas on whole batches: for the 10⁴-10⁶ small systems of the
    likelihood this is 3-5× faster than ``numpy.linalg.cholesky`` on a stack, and the entries may
    broadcast (the 16 change patterns only differ on the diagonal).

    Parameters
    ----------
    M : ndarray[4, 4, ...] or nested list
        ``M[i][j]``: arrays that broadcast together.

    Returns
    -------
    list of list of ndarray
        ``L[i][j]`` for j ≤ i.
    """
    k = len(M)
    L: list[list] = [[None] * k for _ in range(k)]
    for j in range(k):
        s = M[j][j]
        for m in range(j):
            s = s - L[j][m] * L[j][m]
        L[j][j] = np.sqrt(s)
        inv = 1.0 / L[j][j]
        for i in range(j + 1, k):
            s = M[i][j]
            for m in range(j):
                s = s - L[i][m] * L[j][m]
            L[i][j] = s * inv
    return L


def forward4(L: list, b) -> list:
    """Solve L w = b for a batch of 4 × 4 lower triangular systems.

    Parameters
    ----------
    L : nested list
        :func:`cholesky4`'s factor.
    b : list of ndarray
        ``b[i]``, broadcasting with L's entries.

    Returns
    -------
    list of ndarray
        w.
    """
    k = len(L)
    w: list = []
    for i in range(k):
        s = b[i]
        for m in range(i):
            s = s - L[i][m] * w[m]
        w.append(s / L[i][i])
    return w


def backward4(L: list, w) -> list:
    """Solve Lᵀ x = w for a batch of 4 × 4 systems.

    Parameters
    ----------
    L : nested list
        :func:`cholesky4`'s factor.
    w : list of ndarray
        :func:`forward4`'s solution.

    Returns
    -------
    list of ndarray
        x.
    """
    k = len(L)
    x = [None] * k
    for i in reversed(range(k)):
        s = w[i]
        for m in range(i + 1, k):
            s = s - L[m][i] * x[m]
        x[i] = s / L[i][i]
    return x


def logdet4(L: list) -> np.ndarray:
    """Log det(L Lᵀ) = 2 Σ log L_ii of a batch of Cholesky factors.

    Parameters
    ----------
    L : nested list
        :func:`cholesky4`'s factor.

    Returns
    -------
    ndarray
    """
    return 2.0 * sum(np.log(L[i][i]) for i in range(len(L)))


def inverse_diagonal4(L: list) -> list:
    """The diagonal of (L Lᵀ)⁻¹: Σ_i (L⁻¹)_ij² per column j.

    Parameters
    ----------
    L : nested list
        :func:`cholesky4`'s factor.

    Returns
    -------
    list of ndarray
        The four diagonal entries.
    """
    k = len(L)
    inv: list[list] = [[None] * k for _ in range(k)]
    for j in range(k):
        inv[j][j] = 1.0 / L[j][j]
        for i in range(j + 1, k):
            s = L[i][j] * inv[j][j]
            for m in range(j + 1, i):
                s = s + L[i][m] * inv[m][j]
            inv[i][j] = -s / L[i][i]
    return [sum(inv[i][j] * inv[i][j] for i in range(j, k)) for j in range(k)]


# --- the observation and the tilt design ---------------------------------------------------


@dataclass(frozen=True)
class Observation:
    """One unit's data: ``y[3, m]`` per accelerometer (output form) with noise ``S[m, m]``, or
    ``S[3, m, m]`` per accelerometer where the turntable's errors are marginalised
    (:func:`table_covariance`).

    Attributes
    ----------
    kind : str
        'coefficients' or 'raw'.
    y : ndarray[3, m]
        The data per accelerometer (output form).
    S : ndarray[m, m] or ndarray[3, m, m]
        Their covariance (one, or one per accelerometer with the table sources
        marginalised).
    """

    kind: str  # 'coefficients' or 'raw'
    y: np.ndarray
    S: np.ndarray

    @property
    def m(self) -> int:
        """Number of observations (units sharing the tilt)."""
        return self.y.shape[1]

    def whitening(self) -> tuple[np.ndarray, np.ndarray | float]:
        """(L_S⁻¹ [m, m], log|S|), or per accelerometer ([3, m, m], [3])."""
        try:
            L = np.linalg.cholesky(self.S)
        except np.linalg.LinAlgError:
            raise ConfigError(
                "attribution needs a noise model: set noise.white (or quantization, "
                "bias_drift) > 0; without measurement noise the likelihood is singular"
            ) from None
        logdet = 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(axis=-1)
        return np.linalg.inv(L), (float(logdet) if self.S.ndim == 2 else logdet)


def _noise_white2(noise) -> float:
    return noise.white**2 + noise.quantization**2 / 12.0


def table_covariance(K: np.ndarray, second: np.ndarray, rows: int) -> np.ndarray:
    """Per accelerometer, the covariance a table source adds to its data:
    ``Σ_jj' K_ij K_ij' E[Δ[r, j] Δ[r', j']]`` with Δ the source's effect on the specific forces
    (``rows`` = P positions) or on their least-squares image (``rows`` = 4).

    Parameters
    ----------
    K : ndarray[3, 3]
        The reference unit's response [output/g].
    second : ndarray[rows·3, rows·3]
        The source's second moment of Δ, vec over (r, j), mean included [g²].
    rows : int
        P (raw outputs) or 4 (coefficients).

    Returns
    -------
    ndarray[3, rows, rows]
        [output units²] for raw outputs, the coefficients' units² for coefficients.
    """
    S2 = second.reshape(rows, 3, rows, 3)
    return np.einsum("ij,rjsk,ik->irs", K, S2, K)


def _image(src) -> np.ndarray:
    """A force source's least-squares image's second moment (its ``second``), which every
    table source has (only the levelling term, which attribution takes as a parameter, has
    none).
    """
    assert src.second is not None, src.source
    return src.second


def coefficient_observation(
    measured: np.ndarray, form: str, scheme: Scheme, noise, table=(), K=None
) -> Observation:
    """The 12 measured coefficients as an :class:`Observation`:
    each accelerometer's four (k0, K row) with the noise's covariance, plus the table sources'
    covariance (:func:`table_covariance`) marginalised through the reference unit's response.

    Parameters
    ----------
    measured : ndarray[12]
        The measured coefficients, config form.
    form : {'output', 'normalised'}
        The config's form.
    scheme : Scheme
        The calibration scheme.
    noise : Noise
        The output noise (white, quantisation, drift) [output units].
    table : sequence of ForceSource
        The configured turntable and gravity sources' moments.
    K : ndarray[3, 3], optional
        The reference unit's response [output/g] (needed with ``table``).

    Returns
    -------
    Observation
    """
    c_out = convert(np.asarray(measured, dtype=float), form, "output")
    S = scheme.estimate_covariance(np.sqrt(_noise_white2(noise)), noise.bias_drift)
    if table:
        S = S[None] + sum(table_covariance(K, _image(src), 4) for src in table)
    return Observation("coefficients", to_blocks(c_out), S)


def raw_observation(outputs: np.ndarray, scheme: Scheme, noise, table=(), K=None) -> Observation:
    """Per-position outputs as an :class:`Observation` (``table``, ``K``:
    as :func:`coefficient_observation`, through each position's specific force).

    Parameters
    ----------
    outputs : ndarray[P, 3]
        Each position's mean outputs [output units].
    scheme : Scheme
        The calibration scheme.
    noise : Noise
        The output noise [output units].
    table : sequence of ForceSource
        The configured turntable and gravity sources' moments.
    K : ndarray[3, 3], optional
        The reference unit's response [output/g].

    Returns
    -------
    Observation
    """
    S = scheme.output_covariance(np.sqrt(_noise_white2(noise)), noise.bias_drift)
    if table:
        P = scheme.n_positions
        S = S[None] + sum(table_covariance(K, src.force_second, P) for src in table)
    return Observation("raw", np.asarray(outputs, dtype=float).T.copy(), S)


@dataclass(frozen=True)
class TiltDesign:
    """D(θ) of a scheme and convention, vectorised over tilt samples.

    Attributes
    ----------
    scheme : Scheme
        The calibration scheme.
    convention : str
        The tilt convention.
    kind : str
        'coefficients' or 'raw'.
    """

    scheme: Scheme
    convention: str
    kind: str  # 'coefficients' or 'raw'

    def __call__(self, theta_arcsec: np.ndarray) -> np.ndarray:
        """``theta_arcsec[n, 3]`` -> ``D[n, m, 4]``."""
        th = np.atleast_2d(theta_arcsec) * ARCSEC
        R = rotation_soa(th[:, 0], th[:, 1], th[:, 2])  # [3, 3, n]
        conv = CONVENTIONS[self.convention]
        n = th.shape[0]
        if self.kind == "coefficients":
            F = conv.projection(self.scheme, R)  # [4, 3, n]
            D = np.empty((n, 4, 4))
            D[:, :, 0] = 0.0
            D[:, 0, 0] = 1.0
            D[:, :, 1:] = np.moveaxis(F, -1, 0)
            return D
        f = conv.forces(self.scheme, R)  # [P, 3, n]
        D = np.ones((n, self.scheme.n_positions, 4))
        D[:, :, 1:] = np.moveaxis(f, -1, 0)
        return D


# --- the kernel of the pattern sums ------------------------------------------------------------

KERNELS = ("auto", "numpy", "numba")
_compiled = None
_broken = False


def _load():
    global _compiled
    if _compiled is None:
        # optional heavy dependency: numba (mcal[fast]), loaded only when chosen
        from . import _numba_terms

        # One call compiles it (or reads numba's cache) here, so that forked workers inherit
        # the machine code instead of each compiling it.
        z = np.zeros
        _numba_terms.terms(
            z((1, 3, 4, 4)), z((1, 3, 4)), z(1).reshape(1, 1).repeat(3, 1), np.ones((3, 1, 4)),
            z((3, 1)), 0.0, True, np.zeros((1, 4), np.bool_), z((3, 0)), z((3, 0)), z((3, 0)),
            z((3, 0)), slab.table(), *slab.GL, np.empty((1, 3, 1)), np.empty((1, 3, 0)),
        )  # fmt: skip
        _compiled = _numba_terms.terms
    return _compiled


def resolve_kernel(kernel: str = "auto") -> str:
    """The kernel of the pattern sums.

    Parameters
    ----------
    kernel : {'auto', 'numpy', 'numba'}
        ``auto`` takes numba when it is installed and loads (it saves more than its 0.4-0.5 s
        load on the first unit), ``numba`` insists on it, ``numpy`` never loads it.

    Returns
    -------
    str
        ``'numpy'`` or ``'numba'``.

    Raises
    ------
    MissingExtra
        ``numba`` without numba installed (one line naming the extra).
    """
    global _broken
    source = "compute.kernel"
    if kernel == "auto" and runtime.get("kernel"):  # as the engine's kernel
        kernel, source = runtime.get("kernel"), "mcal.options(kernel)"
    if kernel not in KERNELS:
        raise ConfigError(f"{source} = {kernel!r}: allowed: 'auto', 'numpy' or 'numba'")
    if kernel == "numpy":
        return "numpy"
    if kernel == "numba":
        require_extra("fast", f"{source}: numba")
    else:
        if _broken or not installed():
            return "numpy"
    try:
        _load()
    except Exception as exc:  # an installed numba that does not work here
        if kernel == "numba":
            raise MissingExtra(
                f"{source}: numba is installed but the attribution kernel does not load "
                f"({type(exc).__name__}: {exc}); use numpy, or reinstall 'mcal[fast]'"
            ) from exc
        _broken = True
        return "numpy"
    return "numba"


# --- the spike-and-slab marginal likelihood --------------------------------------------------

#: (pattern, coefficient) index pairs where the coefficient is changed, and the [32, 16]
#: matrix that sums a pattern's pairs.
_CHANGED_PAIRS = np.nonzero(PATTERNS)
_PAIRS_TO_PATTERNS = (np.arange(16)[None, :] == _CHANGED_PAIRS[0][:, None]).astype(float)


@dataclass(frozen=True)
class Projected:
    """The whitened sufficient statistics at a batch of tilts (module docstring): A [n, 3, 4,
    4], b [n, 3, 4], q [n, 3].

    Attributes
    ----------
    A : ndarray[n, 3, 4, 4]
        Jᵀ(LDᵀLD)J per tilt and accelerometer.
    b : ndarray[n, 3, 4]
        Jᵀ LDᵀ r.
    q : ndarray[n, 3]
        |r|².
    """

    A: np.ndarray
    b: np.ndarray
    q: np.ndarray

    def take(self, idx: np.ndarray) -> Projected:
        """The statistics at the tilts ``idx`` of the batch."""
        return Projected(self.A[idx], self.b[idx], self.q[idx])

    @classmethod
    def concatenate(cls, parts: list[Projected]) -> Projected:
        """One batch from several."""
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in "Abq"))


class SpikeSlabLikelihood:
    """p(y | θ) of one unit with
    its coefficients integrated out (module docstring).

    Parameters
    ----------
    design : TiltDesign
        The scheme's design as a function of the tilt (its convention).
    obs : Observation
        The unit's data with their covariance (:func:`coefficient_observation`,
        :func:`raw_observation`).
    prior : UnitPrior
        The unit's spike-and-slab prior.
    kernel : {'numpy', 'numba', 'auto'}
        The pattern sums' kernel (:func:`resolve_kernel`).
    """

    def __init__(
        self, design: TiltDesign, obs: Observation, prior: UnitPrior, kernel: str = "numpy"
    ):
        self.design, self.obs, self.prior = design, obs, prior
        self.kernel = resolve_kernel(kernel)
        self.Linv, self.logdet_S = obs.whitening()
        # One whitening for the three accelerometers, or one each ([3, m, m]: the turntable's
        # errors marginalised); then the per-accelerometer part of log|S| is carried in
        # logdet_sigma and const holds the rest.
        self.per_acc = obs.S.ndim == 3
        if self.per_acc:
            self.y_white = np.einsum("imk,ik->mi", self.Linv, obs.y)  # [m, 3]
        else:
            self.y_white = self.Linv @ obs.y.T  # [m, 3]
        self.Jt = np.swapaxes(prior.J, -1, -2)  # [3, 4, 4]
        # Pattern-independent constant and per-pattern log|Σ_z| [3, 16].
        self.flat = prior.slab != "normal"  # changed coefficients get a flat prior first
        var = prior.pattern_variance
        # Precisions with each pattern's changed coefficients free (flat): the fit check's
        # and the data-alone comparison's, and the likelihood's own under the log-uniform slab.
        self.inv_var_free = np.where(PATTERNS[None], 0.0, 1.0 / var)  # [3, 16, 4]
        if self.flat:
            assert prior.change_low is not None and prior.change_range is not None
            self.inv_var = self.inv_var_free
            self.logdet_sigma = np.where(PATTERNS[None], -_LOG2PI, np.log(var)).sum(axis=-1)
            self.slab_low = to_blocks(prior.change_low)  # [3, 4]
            self.slab_high = to_blocks(prior.change_range)
            j = _CHANGED_PAIRS[1]
            self.slab_g = slab.ExpectedDensity(self.slab_low[:, j], self.slab_high[:, j])
            g = self.slab_g
            self._scales = tuple(
                np.ascontiguousarray(np.broadcast_to(v, (3, len(j))), dtype=float)
                for v in (g.log_low, g.log_high, g.norm, g.high)
            )
        else:
            self.inv_var = 1.0 / var
            self.logdet_sigma = np.log(var).sum(axis=-1)
        if self.per_acc:
            self.logdet_sigma = self.logdet_sigma + np.asarray(self.logdet_S)[:, None]
            self.const = -0.5 * obs.m * _LOG2PI
        else:
            self.const = -0.5 * (self.logdet_S + obs.m * _LOG2PI)
        #: Σ over the accelerometers of the pattern-free constant (the full path's)
        self.const_total = 3 * self.const - 0.5 * (
            float(np.sum(self.logdet_S)) if self.per_acc else 0.0
        )
        self._inv_var_c = np.ascontiguousarray(np.broadcast_to(self.inv_var, (3, 16, 4)))
        self._logdet_sigma_c = np.ascontiguousarray(self.logdet_sigma, dtype=float)

    def project(self, theta: np.ndarray) -> Projected:
        """A = Jᵢᵀ(LDᵀLD)Jᵢ, b = Jᵢᵀ LDᵀ r, q = |r|² with LD = L_S⁻¹D, r = L_S⁻¹(y − D x_ref)."""
        if self.per_acc:
            return self._project_each(theta)
        LD = self.Linv @ self.design(theta)  # [n, m, 4]
        r = self.y_white[None] - LD @ self.prior.x_ref.T  # [n, m, 3]
        B = np.swapaxes(LD, -1, -2) @ LD  # [n, 4, 4]
        A = self.Jt[None] @ B[:, None] @ self.prior.J[None]  # [n, 3, 4, 4]
        c = np.swapaxes(LD, -1, -2) @ r  # [n, 4, 3]
        b = (self.Jt[None] @ np.swapaxes(c, -1, -2)[..., None])[..., 0]  # [n, 3, 4]
        q = (r * r).sum(axis=1)  # [n, 3]
        return Projected(A, b, q)

    def _project_each(self, theta: np.ndarray) -> Projected:
        """:meth:`project` with each accelerometer's own whitening L_i⁻¹ [3, m, m]."""
        LD = np.einsum("imk,nkl->niml", self.Linv, self.design(theta))  # [n, 3, m, 4]
        r = self.y_white.T[None] - np.einsum("niml,il->nim", LD, self.prior.x_ref)  # [n, 3, m]
        B = np.swapaxes(LD, -1, -2) @ LD  # [n, 3, 4, 4]
        A = self.Jt[None] @ B @ self.prior.J[None]  # [n, 3, 4, 4]
        c = np.einsum("niml,nim->nil", LD, r)  # [n, 3, 4]
        b = (self.Jt[None] @ c[..., None])[..., 0]  # [n, 3, 4]
        q = (r * r).sum(axis=-1)  # [n, 3]
        return Projected(A, b, q)

    def _systems(self, p: Projected, inv: np.ndarray):
        """Cholesky factor of A + diag(inv) and the right-hand side, as broadcasting entries:
        ``inv`` [n, 3, P, 4] (P patterns) or [n, 3, 4] (one each).
        """
        extra = inv.ndim == 4
        A = p.A[:, :, None] if extra else p.A  # [n, 3, (1,) 4, 4]
        M = [[A[..., i, j] for j in range(4)] for i in range(4)]
        for i in range(4):
            M[i][i] = M[i][i] + inv[..., i]
        b = p.b[:, :, None] if extra else p.b
        return cholesky4(M), [b[..., i] for i in range(4)]

    def pattern_terms(self, theta: np.ndarray) -> np.ndarray:
        """Log N_z(y_i | θ) for every tilt, accelerometer and pattern, [n, 3, 16]."""
        p = self.project(theta)
        if self.kernel == "numba":
            return self._compiled_terms(p)
        L, b = self._systems(p, self.inv_var[None])
        w = forward4(L, b)
        quad = p.q[..., None] - sum(wi * wi for wi in w)
        terms = self.const - 0.5 * (quad + logdet4(L) + self.logdet_sigma[None])
        if self.flat:
            terms = terms + self._slab_terms(L, w)
        return terms

    def _compiled_terms(self, p: Projected) -> np.ndarray:
        """:meth:`pattern_terms` from the projection, in the compiled kernel."""
        n = len(p.q)
        out = np.empty((n, 3, 16))
        npair = len(_CHANGED_PAIRS[0]) if self.flat else 0
        g = np.empty((n, 3, npair))
        scales = self._scales if self.flat else (np.zeros((3, 0)),) * 4
        _load()(
            np.ascontiguousarray(p.A), np.ascontiguousarray(p.b), np.ascontiguousarray(p.q),
            self._inv_var_c, self._logdet_sigma_c, float(self.const), self.flat, PATTERNS,
            *scales, slab.table(), *slab.GL, out, g,
        )  # fmt: skip
        return out + g @ _PAIRS_TO_PATTERNS if self.flat else out

    def _slab_terms(self, L: list, w: list) -> np.ndarray:
        """Σ over a pattern's changed coefficients of log g(μ_j, P_jj) (module docstring),
        [n, 3, 16], from the flat-prior factor L and forward solution w.
        """
        mu = np.stack(backward4(L, w), axis=-1)  # [n, 3, 16, 4]
        var = np.stack(inverse_diagonal4(L), axis=-1)
        z, j = _CHANGED_PAIRS  # the 32 (pattern, coefficient) pairs with the coefficient changed
        g = self.slab_g(mu[..., z, j], var[..., z, j])  # [n, 3, 32]
        return g @ _PAIRS_TO_PATTERNS

    def _fitted(self, theta: np.ndarray, patterns: np.ndarray):
        """At one tilt [3] with the coefficients of ``patterns`` [3] free (flat prior) and the
        others at their spike: the projection, the factor, the forward solution.
        """
        p = self.project(np.asarray(theta, dtype=float)[None])
        L, b = self._systems(p, self.inv_var_free[np.arange(3), patterns][None])
        return p, L, forward4(L, b)

    def free_residuals(self, theta: np.ndarray) -> np.ndarray:
        """The whitened squared residual of each accelerometer's data under each of its 16
        patterns, the pattern's coefficients fitted freely and the others held to their spike,
        at one tilt [3], [3, 16]: under the model χ² with m − (number changed) degrees of
        freedom. One projection for every pattern.
        """
        p = self.project(np.asarray(theta, dtype=float)[None])
        L, b = self._systems(p, self.inv_var_free[None])
        w = forward4(L, b)
        return (p.q[..., None] - sum(wi * wi for wi in w))[0]

    def tilt_only_residual(self, theta: np.ndarray) -> np.ndarray:
        """:meth:`free_residuals` of the pattern with nothing changed, summed over the
        accelerometers, at many tilts ``theta`` [n, 3]: [n].
        """
        p = self.project(np.atleast_2d(theta))
        L, b = self._systems(p, np.broadcast_to(self.inv_var_free[:, 0], p.b.shape))
        return (p.q - sum(wi * wi for wi in forward4(L, b))).sum(axis=-1)

    def changed_residual(self, theta: np.ndarray, patterns: np.ndarray) -> np.ndarray:
        """:meth:`free_residuals` of one pattern per accelerometer (``patterns`` [3]), [3]."""
        return self.free_residuals(theta)[np.arange(3), patterns]

    def fitted_residuals(self, theta: np.ndarray, patterns: np.ndarray) -> np.ndarray:
        """Y − D(x_ref + J δ̂) per accelerometer, [3, m], δ̂ the posterior mean of the offsets
        with the coefficients of ``patterns`` free (:meth:`changed_residual`).
        """
        _, L, w = self._fitted(theta, patterns)
        delta = np.stack(backward4(L, w), axis=-1)[0]  # [3, 4]
        D = self.design(np.asarray(theta, dtype=float)[None])[0]  # [m, 4]
        x = self.prior.x_ref + (self.prior.J @ delta[..., None])[..., 0]
        return self.obs.y - x @ D.T

    def log_like(self, theta: np.ndarray, log_pattern_prior: np.ndarray | None = None):
        """Log p(y | θ), [n]; ``log_pattern_prior`` [3, 16] overrides the prior's p_change."""
        lpz = self.prior.log_pattern_prior if log_pattern_prior is None else log_pattern_prior
        return combine(self.pattern_terms(theta), lpz)

    def projected(self, theta: np.ndarray) -> Projected:
        """:meth:`project` of many tilts, in batches of :data:`BATCH`."""
        return Projected.concatenate(
            [self.project(theta[i : i + BATCH]) for i in range(0, len(theta), BATCH)]
        )

    def draw_coefficients(
        self, theta: np.ndarray | Projected, patterns: np.ndarray, eps: np.ndarray
    ) -> np.ndarray:
        """Config-form coefficients [n, 12] drawn from p(c | θ, z, y).

        ``theta`` [n, 3], or its projection; ``patterns`` [n, 3] pattern index per
        accelerometer; ``eps`` [4, n, 3] standard normal.
        """
        p = theta if isinstance(theta, Projected) else self.project(theta)
        inv = self.inv_var[np.arange(3)[None], patterns]  # [n, 3, 4]
        L, b = self._systems(p, inv)
        w = forward4(L, b)
        delta = np.stack(backward4(L, [wi + ei for wi, ei in zip(w, eps, strict=True)]))
        # delta [4, n, 3] -> blocks [3, 4, n]
        return self.prior.reference[None] + from_blocks(np.transpose(delta, (2, 0, 1))).T

    def predictive(self, theta: np.ndarray, patterns: np.ndarray):
        """Mean [3, m] and covariance [3, m, m] of y under one tilt [3] and pattern [3]."""
        D = self.design(theta[None])[0]  # [m, 4]
        mean = (D @ self.prior.x_ref.T).T
        var = self.prior.pattern_variance[np.arange(3), patterns]  # [3, 4]
        G = D[None] @ self.prior.J  # [3, m, 4]
        cov = (G * var[:, None, :]) @ np.swapaxes(G, -1, -2) + self.obs.S
        return mean, cov


def _logsumexp_last(a: np.ndarray) -> np.ndarray:
    """Log Σ exp over the last axis (finite inputs; scipy's version costs 25 µs per call)."""
    m = a.max(axis=-1, keepdims=True)
    return np.log(np.exp(a - m).sum(axis=-1)) + m[..., 0]


def combine(terms: np.ndarray, log_pattern_prior: np.ndarray) -> np.ndarray:
    """The log-likelihood summed over the accelerometers, each a mixture over its
    change patterns: Σ_i log Σ_z π(z) N_z.

    Parameters
    ----------
    terms : ndarray[..., 3, 16]
        log N_z(y_i | θ) per accelerometer and pattern.
    log_pattern_prior : ndarray[3, 16]
        log π(z) per accelerometer.

    Returns
    -------
    ndarray[...]
    """
    return _logsumexp_last(terms + log_pattern_prior).sum(axis=-1)


def pattern_posterior(terms: np.ndarray, log_pattern_prior: np.ndarray) -> np.ndarray:
    """P(z | θ, y) of each change pattern, per accelerometer.

    Parameters
    ----------
    terms : ndarray[..., 3, 16]
        log N_z(y_i | θ).
    log_pattern_prior : ndarray[3, 16]
        log π(z).

    Returns
    -------
    ndarray[..., 3, 16]
        Each accelerometer's pattern probabilities (summing to 1 over the 16).
    """
    a = terms + log_pattern_prior
    e = np.exp(a - a.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


__all__ = [
    "ARCSEC",
    "BATCH",
    "Observation",
    "SpikeSlabLikelihood",
    "TiltDesign",
    "coefficient_observation",
    "table_covariance",
    "combine",
    "pattern_posterior",
    "raw_observation",
    "resolve_kernel",
]
