# A hidden torque offset: the plant's actuator adds 0.03 N m to every command and the
# controller does not know. Gains of the study's family at r = 10, alpha = 1.2 (controller
# poles 10 exp(+-2 pi i/3)); 3 s from x(0) = [3.1, 0]. friction-arm explain-gap on the bag
# names torque_offset and fits it to 0.03 (test/test_gap.py).
duration: 3.0
controller_poles: [-5.0, 8.660254]
observer_poles: [-6.0, 10.392305]
initial_state: [3.1, 0.0]
initial_estimate: [3.0, 0.0]
effects: {torque_offset: 0.03}
