# The bundled demo campaign: a navigation-grade triad on a turntable levelled to about
# 10 arcsec, 12-position calibration with per-position white noise, checked against
# typical acceptance tolerances.
name: demo
description: Demo campaign — turntable levelled to ±10″ (1σ 5″), 12 positions, white noise
seed: 1
unit:
  serial: SN-0001
  form: normalised
  k0: [2.0e-4, -1.5e-4, 1.0e-4]         # K0 [g]
  k1: [1000.0, 1000.0, 1000.0]          # output per g (pulses/s per g)
  E: {xy: 2.0e-5, xz: -1.0e-5, yx: 1.5e-5, yz: 0.5e-5, zx: -2.0e-5, zy: 1.0e-5}   # rad
scheme: twelve-180
tilt:
  convention: level
  unit: arcsec
  alpha: {dist: normal, mean: 0, sigma: 5}
  beta: {dist: normal, mean: 0, sigma: 5}
  gamma: {dist: uniform, low: -60, high: 60}
noise:
  white: 0.02                            # output units per position
tolerances:
  k0: {abs: 1.0e-5}                      # g
  k1: {rel: 5.0e-5}
  E: {abs: 4.0e-5}                       # rad (about 8″)
monte_carlo:
  samples: 100000
output:
  dir: reports/demo
  samples: true
