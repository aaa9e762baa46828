clock: realtime
controller_poles:
- -5.0
- 8.660254
duration: 2.0
effects:
  encoder_noise: 1.0e-05
  gravity: -0.15
initial_estimate:
- 3.0
- 0.0
initial_state:
- 3.1
- 0.0
observer_poles:
- -6.0
- 10.392305
