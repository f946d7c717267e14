# The bundled demo campaign: a navigation-grade accelerometer triad (pulse output, about
# 1000 pulses/s per g) calibrated in 12 positions with 180° heading pairs on a turntable
# levelled to about ±10″. The units of a production lot scatter around nominal (spread), so
# some are truly out of tolerance: the summary gives the pass rate and the global risks of
# JCGM 106 — P(conforming and rejected), P(non-conforming and accepted) — and the conditional
# rates under their own names.
name: demo
description: Demo lot — 12 positions (180° pairs), table levelled to σ = 5″, pulse noise, lot spread
seed: 1
unit:
  serial: LOT-2026-12
  output_unit: pulse/s                   # the output k1 is per g of (the certificate prints it)
  form: normalised                       # K0 in g, E in rad
  k0: [2.0e-4, -1.5e-4, 1.0e-4]          # K0 [g]
  k1: [1000.0, 1000.0, 1000.0]           # pulses/s per g
  E: {xy: 2.0e-5, xz: -1.0e-5, yx: 1.5e-5, yz: 0.5e-5, zx: -2.0e-5, zy: 1.0e-5}   # rad
  spread:                                # true − nominal across the lot
    k0: {dist: normal, sigma: 2.0e-5}    # g
    k1: {dist: normal, sigma: 0.02}      # pulses/s per g (20 ppm)
    E: {dist: normal, sigma: 1.0e-5}     # rad (about 2″)
scheme: twelve-180
tilt:
  convention: level
  unit: arcsec
  alpha: {dist: normal, mean: 0, sigma: 5}
  beta: {dist: normal, mean: 0, sigma: 5}
  gamma: {dist: uniform, low: -60, high: 60}
noise:
  white: 0.01                            # pulses per position (accumulated output)
  quantization: 0.001                    # output resolution
tolerances:
  source: "illustrative specification DS-ACC-01 rev. A (not a real product)"
  k0: {abs: 5.0e-5}                      # g (50 µg)
  k1: {rel: 5.0e-5}                      # 50 ppm of nominal
  E: {abs: 4.0e-5}                       # rad (about 8″)
decision:                                # ILAC-G8 decision rule; u from the campaign itself
  rule: simple                           # simple | guarded | non-binary
  coverage_factor: 2                     # U = 2u (stated on every result)
  # guard: {r: 1.0}                      # with rule guarded or non-binary: w = 1·U
monte_carlo:
  samples: 100000
output:
  dir: reports/demo
  samples: true
calibration:                             # mcal calibrate: fit of the station's raw outputs
  noise: residuals                       # Type A from the residuals (or per-position, model)
  tilt: auto                             # twelve-180 in the level convention identifies the tilt
lab:                                     # the certificate's ISO/IEC 17025 §7.8.2.1 items
  name: Example Inertial Calibration Laboratory
  location: at the laboratory, hall B
  address: 1 Gyro Lane, Testville
  item: navigation-grade accelerometer triad, pulse output
  condition: as new, no visible damage
  received: "2026-12-09"
  measured: "2026-12-10"
  method: "procedure EICL-ACC-12 rev. 3"
  deviations: none
  environment: 23.0 ± 0.5 °C, 45 % RH
  turntable: TT-3 three-axis turntable, s/n 0417
  levelling_spec: 10                     # arcsec
  station: DAQ-2 pulse counter, s/n 118
  traceability: local gravity from the national gravity survey; turntable angles calibrated by the national metrology institute
  # customer and authorised_by are given on the command line (make demo)
