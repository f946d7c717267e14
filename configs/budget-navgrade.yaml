# Uncertainty budget of a navigation-grade accelerometer triad (pulse output, ~1000 pulses/s
# per g) calibrated in 12 positions (180° heading pairs) on a three-axis turntable with the
# error magnitudes of a good laboratory table: base levelled to σ = 5″, each axis set to
# σ = 3″ at every position, axes non-orthogonal by 5″, outer-axis wobble σ = 1″, local g
# known to 2e-5 m/s². `mcal run configs/budget-navgrade.yaml` writes the budget (which source
# dominates each coefficient, first- and second-order GUM beside Monte Carlo) into
# summary.json and the report; docs/budget.md discusses the result.
name: budget-navgrade
description: Budget — navigation-grade triad, 12 positions, a real turntable's errors
seed: 5
unit:
  serial: NAV-1
  form: normalised
  k0: [2.0e-4, -1.5e-4, 1.0e-4]          # K0 [g]
  k1: [1000.0, 1000.0, 1000.0]           # pulses/s per g
  E: {xy: 2.0e-5, xz: -1.0e-5, yx: 1.5e-5, yz: 0.5e-5, zx: -2.0e-5, zy: 1.0e-5}   # rad
scheme: twelve-180
tilt:
  convention: level
  unit: arcsec
  alpha: {dist: normal, mean: 0, sigma: 5}
  beta: {dist: normal, mean: 0, sigma: 5}
  gamma: {dist: uniform, low: -60, high: 60}
turntable:                               # arcsec
  position_error: {dist: normal, sigma: 3}
  orthogonality: {inner_middle: {dist: normal, sigma: 5}, middle_outer: {dist: normal, sigma: 5}}
  wobble: {dist: normal, sigma: 1}
gravity: {value: 9.80665, u: 2.0e-5}     # m/s²
noise:
  white: 0.002                           # pulses per position (accumulated output)
  quantization: 0.001
tolerances:
  k0: {abs: 5.0e-5}
  k1: {rel: 5.0e-5}
  E: {abs: 4.0e-5}
monte_carlo:
  samples: 100000
  n_dig: 2
  budget_samples: 100000
output:
  dir: reports/budget-navgrade
  samples: false
