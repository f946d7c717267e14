# Reproduces Table 1 of Xu et al. 2019 (J. Nanjing Univ. Aeronaut. Astronaut. 51(S):63-67):
# the 12-position calibration of eq. 7 with the turntable tilted by alpha = beta = gamma,
# body convention (the paper's eq. 17), no noise, one calibration per tilt value.
#
# The paper does not publish its unit's coefficients. k1 = 1 makes E in output/g equal to
# the normalised misalignment in rad, the units of the paper's 0.02 limit. The bias value
# does not change a relative error (any nonzero K0 gives the same table); 1e-3 g is used.
# The misalignments were fitted by least squares to the table's scale-factor columns
# (mcal.paper.xu2019.fit_misalignments: two per accelerometer over the 25 rows); each
# column is then reproduced within 6.3e-9 (the table prints 8 decimals).
name: xu2019-table1
description: >-
  Xu et al. 2019, Table 1 — relative errors of bias and scale factor at turntable tilt
  α = β = γ (转台不水平度误差对加速度计标定精度影响分析)
seed: 0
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
  white: 0
tolerances:
  E: {abs: 0.02}          # the paper's misalignment limit
monte_carlo:
  samples: 1
sweep:
  tilt: [1, 1.5, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 200, 300, 400, 500,
         1000, 2000, 3000, 3600, 3700, 3800, 4000, 5000, 6000]
output:
  dir: reports/xu2019-table1
  samples: true
