# The identification experiment (flexlink_hw/README.md section 9): lay it over the rig's graph,
#   flexlink launch GRAPH --params-file flexlink_hw/params/identification.yaml --duration 60 --record BAG
# The trajectory becomes a multisine: equal hub acceleration on every line k / 10 s over 0.5-15 Hz (the
# band of the FLEXGAGE's first two modes), a peak hub excursion of 0.05 rad, after the graph's t0 and a
# 1 s fade-in. The controller turns low-gain: a switching gain Ks of 0.2 (linear gain Ks/phi = 4 1/s
# inside the graph's boundary layer) and lambda 5 1/s, which lets the link ring less under the excitation:
# on a FLEXGAGE with EI -25 %, zeta 0.01 and a 20 g payload the gauge's tip deflection peaked at 7.8 mm
# under this set and 13 mm under the shipped rig graph's gains (the bridge's tip_limit: 60 mm); the
# certificate finds this set stable on every rig of that graph's box (its comment), with a delay margin of
# 11 samples or more. Halve the amplitude for a first run on an unknown arm and watch
# `flexlink topic echo hardware_bridge/status`.
trajectory:
  ros__parameters:
    profile: multisine
    amplitude: 0.05
    f_low: 0.5
    f_high: 15.0
    multisine_period: 10.0
controller:
  ros__parameters:
    Ks: 0.2
    lambda: 5.0
