# Attribution worked example on the seed paper's unit (Xu et al. 2019): body convention,
# the paper's 12-position scheme, the misalignments fitted to its Table 1 (k1 = 1, so E in
# output/g equals the normalised misalignment in rad). Measured coefficients of three units
# are in configs/xu2019-measured.csv (made by scripts/make_demo_measured.py):
#   SN-A  healthy, table within spec                 -> accept
#   SN-B  healthy, table tilted by 4500″ (α=β=γ)     -> E_xy, E_yz fail 0.02: the turntable
#   SN-C  table level, E_xy genuinely changed        -> E_xy fails 0.02: the unit
name: xu2019-attribution
description: Attribution worked example — the seed paper's unit, tolerance |E| ≤ 0.02
seed: 11
unit:
  serial: xu2019-unit
  form: normalised
  k0: [1.0e-3, 1.0e-3, 1.0e-3]
  k1: [1.0, 1.0, 1.0]
  E:
    xy: 0.0032922367094433223
    xz: 0.0033129199868606467
    yx: 0.007358956700335873
    yz: 0.00029143448355165594
    zx: -0.003530278106362536
    zy: 0.0036096685029139495
scheme: xu2019
tilt:
  convention: body
  unit: arcsec
  equal: 0
noise:
  white: 1.0e-6            # output units (here g): 1 µg per position
tolerances:
  k0: {abs: 1.0e-4}        # g
  k1: {rel: 1.0e-3}
  E: {abs: 0.02}           # the paper's misalignment limit
inference:
  reference_sigma: {k0: 1.0e-5, k1: 1.0e-5, E: 1.0e-5}   # the unit's repeatability
  # changed_sigma: default the tolerance half-width (k0 1e-4 g, k1 1e-3, E 0.02)
  p_change: 0.1                                            # P(a coefficient changed)
  tilt_prior: {dist: uniform, low: -7200, high: 7200}      # arcsec, per angle
  turntable_spec: 10                                       # arcsec
  prior_beyond_spec: 0.5                                   # P(table beyond its spec)
  beyond_spec_prior: log-uniform                           # scale-free beyond the spec
  threshold: 0.95
  credible: 0.9
  walkers: 32
  steps: 600
monte_carlo:
  samples: 1
output:                                          # each command writes a folder of its own
  dir: reports/xu2019-units                      # mcal run
  attribution_dir: reports/xu2019-attribution    # mcal infer
