"""The Bayesian model behind attribution: tilt and true coefficients from measured data.

For fixed tilt the measured data are linear in the true coefficients (DESIGN §2.7). Per
accelerometer i, with ``x_i = (k0_i, K_i0, K_i1, K_i2)`` in output form::

    y_i = D(θ) x_i + e_i,        e_i ~ N(0, S)

Coefficient data (the 12 fitted coefficients): ``y_i = (k̂0_i, K̂_i0, K̂_i1, K̂_i2)``,
``D(θ) = [e_0 | F(θ)]`` (4×4, F the least-squares image of the specific forces, see
:mod:`mcal.physics.model`) and ``S = σ²(AᵀA)⁻¹ + σ_d²(HD)(HD)ᵀ`` (quantisation adds q²/12 to
σ², Sheppard's correction). Raw per-position outputs: ``y_i`` = the P outputs, ``D(θ) =
[1, f_p(θ)]`` (P×4) and ``S = σ² I + σ_d² DDᵀ``. In the body convention ``D = diag(1, R)``:
the estimates are ``k̂0 = k0``, ``K̂ = K Rᵀ``.

With a Gaussian prior ``x_i ~ N(m_i, P_i)`` the coefficients integrate out in closed form:
``y_i | θ ~ N(D m_i, D P_i Dᵀ + S)``, so the sampler needs only the 2-3 tilt angles. The
three accelerometers are independent given θ.

Priors are given in the config's coefficient form. In the normalised form (K0 = k0/k1,
e = E/k1) they are carried to the output form to first order (x = J c around the reference):
their relative widths are 1e-5-ish, so the second-order term is ~1e-10 of the width. The
full-dimensional path (:func:`full_log_posterior`) uses the exact transform.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.special import expit, logit

from ..physics.coefficients import AXES, E_POSITIONS, INDEX, convert
from ..physics.model import CONVENTIONS
from ..physics.rotations import rotation_soa
from ..physics.schemes import Scheme

ARCSEC = np.pi / 648000.0
ANGLES = ("alpha", "beta", "gamma")
_LOG2PI = np.log(2.0 * np.pi)

#: Index into the 12 coefficients of x_i = (k0_i, K_i0, K_i1, K_i2) for each accelerometer.
X_INDEX = np.array(
    [
        [
            INDEX[f"k0_{a}"],
            *(INDEX[f"k1_{a}"] if j == i else INDEX[f"E_{a}{AXES[j]}"] for j in range(3)),
        ]
        for i, a in enumerate(AXES)
    ]
)


def to_blocks(c: np.ndarray) -> np.ndarray:
    """Coefficients ``c[12, ...]`` -> per-accelerometer ``x[3, 4, ...]`` (see X_INDEX)."""
    return np.asarray(c)[X_INDEX]


def from_blocks(x: np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_blocks`: ``x[3, 4, ...]`` -> ``c[12, ...]``."""
    x = np.asarray(x)
    c = np.empty((12,) + x.shape[2:])
    c[X_INDEX.ravel()] = x.reshape((12,) + x.shape[2:])
    return c


def output_jacobian(c: np.ndarray, form: str) -> np.ndarray:
    """d(output-form coefficients)/d(form coefficients) at ``c`` (config form), [12, 12]."""
    if form == "output":
        return np.eye(12)
    J = np.zeros((12, 12))
    k1 = c[3:6]
    for i in range(3):
        J[i, i] = k1[i]  # k0 = K0 k1
        J[i, 3 + i] = c[i]
        J[3 + i, 3 + i] = 1.0
    for name, (acc, _) in E_POSITIONS.items():
        r = INDEX[name]
        J[r, r] = k1[acc]  # E = e k1
        J[r, 3 + acc] = c[r]
    return J


@dataclass(frozen=True)
class GaussianPrior:
    """x_i ~ N(mean[i], cov[i]) per accelerometer, output form."""

    mean: np.ndarray  # [3, 4]
    cov: np.ndarray  # [3, 4, 4]

    @classmethod
    def from_form(cls, centre: np.ndarray, sigma: np.ndarray, form: str) -> GaussianPrior:
        """Independent N(centre, sigma²) per coefficient in ``form``, carried to output form."""
        J = output_jacobian(centre, form)
        cov12 = J @ np.diag(np.asarray(sigma, dtype=float) ** 2) @ J.T
        mean = to_blocks(convert(centre, form, "output"))
        cov = np.stack([cov12[np.ix_(X_INDEX[i], X_INDEX[i])] for i in range(3)])
        return cls(mean=mean, cov=cov)


@dataclass(frozen=True)
class Observation:
    """One unit's data: y[3, m] per accelerometer with noise covariance S[m, m]."""

    kind: str  # 'coefficients' or 'raw'
    y: np.ndarray
    S: np.ndarray


def coefficient_observation(measured: np.ndarray, form: str, scheme: Scheme, noise) -> Observation:
    """The 12 measured coefficients (config form) as an :class:`Observation`."""
    c_out = convert(np.asarray(measured, dtype=float), form, "output")
    white2 = noise.white**2 + noise.quantization**2 / 12.0
    S = scheme.estimate_covariance(np.sqrt(white2), noise.bias_drift)
    return Observation("coefficients", to_blocks(c_out), S)


def raw_observation(outputs: np.ndarray, scheme: Scheme, noise) -> Observation:
    """Per-position outputs ``[P, 3]`` (output units) as an :class:`Observation`."""
    white2 = noise.white**2 + noise.quantization**2 / 12.0
    S = scheme.output_covariance(np.sqrt(white2), noise.bias_drift)
    return Observation("raw", np.asarray(outputs, dtype=float).T.copy(), S)


@dataclass(frozen=True)
class TiltDesign:
    """D(θ) of a scheme and convention, vectorised over tilt samples."""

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


def log_marginal(D: np.ndarray, obs: Observation, prior: GaussianPrior) -> np.ndarray:
    """log p(y | θ) with the coefficients integrated out, for every θ: ``D[n, m, 4]`` -> [n].

    ``y_i | θ ~ N(D m_i, D P_i Dᵀ + S)``, summed over the three accelerometers.
    """
    Dn = D[:, None]  # [n, 1, m, 4]
    mu = (Dn @ prior.mean[None, :, :, None])[..., 0]  # [n, 3, m]
    C = Dn @ prior.cov[None] @ np.swapaxes(Dn, -1, -2) + obs.S  # [n, 3, m, m]
    L = np.linalg.cholesky(C)
    z = np.linalg.solve(L, (obs.y[None] - mu)[..., None])[..., 0]
    logdet = 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(axis=-1)
    m = obs.y.shape[1]
    return -0.5 * ((z**2).sum(axis=-1) + logdet + m * _LOG2PI).sum(axis=-1)


def conditional(D: np.ndarray, obs: Observation, prior: GaussianPrior):
    """Posterior of x given θ (Gaussian): mean [n, 3, 4] and covariance [n, 3, 4, 4]."""
    PDt = np.einsum("ikl,nml->nikm", prior.cov, D)  # P Dᵀ [n, 3, 4, m]
    C = np.einsum("nmk,nikp->nimp", D, PDt) + obs.S  # [n, 3, m, m]
    r = obs.y[None] - np.einsum("nmk,ik->nim", D, prior.mean)
    gain = np.linalg.solve(C, np.swapaxes(PDt, -1, -2))  # C⁻¹ D P  [n, 3, m, 4]
    mean = prior.mean[None] + np.einsum("nimk,nim->nik", gain, r)
    cov = prior.cov[None] - np.einsum("nikm,nimp->nikp", PDt, gain)
    return mean, 0.5 * (cov + np.swapaxes(cov, -1, -2))


@dataclass(frozen=True)
class TiltPrior:
    """Priors on α, β, γ [arcsec]: engine Uniform or Normal distributions, or Fixed (an angle
    that is not sampled: γ in the level convention).

    The sampler works in unbounded coordinates u over the free angles: a uniform angle on
    [lo, hi] is ``θ = lo + (hi − lo)·s(u)`` with the logistic s, a normal one is θ = u. A
    posterior piled against a bound (data that want more tilt than the prior allows) then has
    a smooth exponential tail in u instead of a wall, which the ensemble can explore.
    """

    angles: tuple

    @cached_property
    def free(self) -> list[int]:
        return [k for k, d in enumerate(self.angles) if not d.is_fixed]

    @cached_property
    def _arrays(self):
        """Per free angle: lo, hi, bounded?, normal mean, normal sigma (vectorised maths)."""
        lo, hi, bounded, mean, sigma = [], [], [], [], []
        for k in self.free:
            d = self.angles[k]
            a, b = d.bounds
            lo.append(a)
            hi.append(b)
            bounded.append(bool(np.isfinite(a) and np.isfinite(b)))
            mean.append(getattr(d, "mean", 0.0))
            sigma.append(d.std)
        lo, hi, mean, sigma = map(np.array, (lo, hi, mean, sigma))
        bounded = np.array(bounded)
        width = np.where(bounded, hi - lo, 1.0)
        const = np.where(bounded, -np.log(width), -np.log(sigma * np.sqrt(2 * np.pi))).sum()
        return lo, hi, bounded, mean, sigma, width, float(const)

    def logpdf(self, theta: np.ndarray) -> np.ndarray:
        theta = np.atleast_2d(theta)
        lo, hi, bounded, mean, sigma, _, const = self._arrays
        x = theta[:, self.free]
        inside = np.all((x >= lo) & (x <= hi) | ~bounded, axis=1)
        quad = np.where(bounded, 0.0, ((x - mean) / sigma) ** 2).sum(axis=1)
        return np.where(inside, const - 0.5 * quad, -np.inf)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return np.column_stack([d.sample(rng, n) for d in self.angles])

    @property
    def std(self) -> np.ndarray:
        """Prior standard deviation per angle (0 for a fixed one), [3]."""
        return np.array([0.0 if d.is_fixed else d.std for d in self.angles])

    @property
    def bounds(self) -> list[tuple[float, float]]:
        return [(d.value, d.value) if d.is_fixed else d.bounds for d in self.angles]

    @cached_property
    def _fixed_theta(self) -> np.ndarray:
        return np.array([d.value if d.is_fixed else 0.0 for d in self.angles])

    def to_theta(self, u: np.ndarray) -> np.ndarray:
        """u [n, free] -> θ [n, 3]."""
        u = np.atleast_2d(u)
        lo, _, bounded, _, _, width, _ = self._arrays
        th = np.tile(self._fixed_theta, (len(u), 1))
        th[:, self.free] = np.where(bounded, lo + width * expit(u), u)
        return th

    def to_u(self, theta: np.ndarray) -> np.ndarray:
        """θ [n, 3] -> u [n, free]."""
        x = np.atleast_2d(theta)[:, self.free]
        lo, _, bounded, _, _, width, _ = self._arrays
        p = np.clip((x - lo) / width, 1e-12, 1 - 1e-12)
        return np.where(bounded, logit(p), x)

    def log_jacobian(self, u: np.ndarray) -> np.ndarray:
        """log |dθ/du| summed over the free angles, [n]."""
        u = np.atleast_2d(u)
        _, _, bounded, _, _, width, _ = self._arrays
        # log((hi − lo) s (1 − s)) = log(hi − lo) − softplus(u) − softplus(−u)
        j = np.log(width) - np.logaddexp(0, u) - np.logaddexp(0, -u)
        return np.where(bounded, j, 0.0).sum(axis=1)

    def u_scale(self) -> np.ndarray:
        """Prior standard deviation in u (logistic: π/√3; normal: its sigma), [free]."""
        _, _, bounded, _, sigma, _, _ = self._arrays
        return np.where(bounded, np.pi / np.sqrt(3), sigma)


def with_prior(tilt: TiltPrior, log_like):
    """log π(θ) + log_like(θ), vectorised; the likelihood is evaluated only inside the prior."""

    def f(theta):
        theta = np.atleast_2d(theta)
        lp = tilt.logpdf(theta)
        out = np.full(len(theta), -np.inf)
        ok = np.isfinite(lp)
        if ok.any():
            out[ok] = lp[ok] + log_like(theta[ok])
        return out

    return f


def in_u(tilt: TiltPrior, log_post_theta):
    """A log posterior over θ as one over u (with the Jacobian), vectorised."""

    def f(u):
        u = np.atleast_2d(u)
        return log_post_theta(tilt.to_theta(u)) + tilt.log_jacobian(u)

    return f


@dataclass(frozen=True)
class Hypothesis:
    """One explanation of the data: a tilt prior and independent coefficient priors
    ``c ~ centre + sigma · z`` in the config's form (z standard normal, or uniform with unit
    variance for the full path's ``'uniform'`` shape)."""

    name: str  # 'turntable' or 'unit'
    tilt: TiltPrior
    centre: np.ndarray  # [12], config form
    sigma: np.ndarray  # [12], config form
    form: str

    @property
    def prior(self) -> GaussianPrior:
        return GaussianPrior.from_form(self.centre, self.sigma, self.form)

    def log_posterior(self, design: TiltDesign, obs: Observation):
        """Unnormalised log p(θ | y) [arcsec], vectorised: ``theta[n, 3]`` -> [n]."""
        prior = self.prior
        return with_prior(self.tilt, lambda theta: log_marginal(design(theta), obs, prior))


def gauss_newton_start(
    design: TiltDesign, obs: Observation, prior: GaussianPrior, iterations: int = 8
) -> np.ndarray:
    """A starting tilt [arcsec]: Gauss-Newton on the predicted mean D(θ) m against y.

    Weighted by the marginal covariance at zero tilt; for small tilts the data are nearly
    linear in θ, so a few steps reach the mode's neighbourhood from θ = 0.
    """
    theta = np.zeros(3)
    h = 1.0  # arcsec
    D0 = design(theta)[0]
    W = np.linalg.inv(np.einsum("mk,ikl,pl->imp", D0, prior.cov, D0) + obs.S)  # [3, m, m]
    for _ in range(iterations):
        base = np.einsum("mk,ik->im", design(theta)[0], prior.mean)
        J = np.empty(base.shape + (3,))
        for k in range(3):
            d = np.zeros(3)
            d[k] = h
            J[..., k] = (np.einsum("mk,ik->im", design(theta + d)[0], prior.mean) - base) / h
        r = obs.y - base
        A = np.einsum("imk,imp,ipl->kl", J, W, J)
        b = np.einsum("imk,imp,ip->k", J, W, r)
        try:
            step = np.linalg.lstsq(A, b, rcond=1e-12)[0]
        except np.linalg.LinAlgError:
            break
        theta = theta + step
        if np.max(np.abs(step)) < 1e-3:
            break
    return theta


def full_log_posterior(hyp: Hypothesis, design: TiltDesign, obs: Observation, shape: str):
    """Unnormalised log posterior over (θ [arcsec, 3], z [12]) without integrating c out.

    ``c = centre + sigma · z`` in the config's form, carried to the output form exactly; z is
    standard normal (``shape = 'normal'``) or uniform on ±√3 (the same standard deviation,
    ``'uniform'``), so non-Gaussian coefficient priors are handled. Needs measurement noise
    (S positive definite).
    """
    S_chol = np.linalg.cholesky(obs.S)
    m = obs.y.shape[1]
    logdet_S = 2.0 * np.log(np.diag(S_chol)).sum()
    half = np.sqrt(3.0)

    def f(params):
        params = np.atleast_2d(params)
        theta, z = params[:, :3], params[:, 3:]
        lp = hyp.tilt.logpdf(theta)
        # Normalised densities of z (the evidence needs them): N(0, I) or U(−√3, √3)^12.
        if shape == "normal":
            lp = lp - 0.5 * (z**2).sum(axis=1) - 6.0 * _LOG2PI
        else:
            inside = np.all(np.abs(z) <= half, axis=1)
            lp = np.where(inside, lp - 12.0 * np.log(2.0 * half), -np.inf)
        out = np.full(len(params), -np.inf)
        ok = np.isfinite(lp)
        if ok.any():
            x = to_blocks(coefficients_from_full(params[ok], hyp).T)  # [3, 4, n]
            pred = np.einsum("nmk,ikn->nim", design(theta[ok]), x)
            r = obs.y[None] - pred  # [n, 3, m]
            w = np.linalg.solve(S_chol, np.moveaxis(r, -1, 1))  # [n, m, 3]
            out[ok] = lp[ok] - 0.5 * ((w**2).sum(axis=(1, 2)) + 3 * (logdet_S + m * _LOG2PI))
        return out

    return f


def coefficients_from_full(params: np.ndarray, hyp: Hypothesis) -> np.ndarray:
    """Output-form coefficients [n, 12] from full-path samples (θ, z)."""
    c_form = hyp.centre[:, None] + hyp.sigma[:, None] * np.atleast_2d(params)[:, 3:].T
    return convert(c_form, hyp.form, "output").T
