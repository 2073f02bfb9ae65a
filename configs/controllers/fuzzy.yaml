# Mamdani fuzzy baseline of the paper, section 5 (pdr_gym.controllers.FuzzyController).
# One single-input single-output controller per prismatic joint:
#   Q = output_gain * u(e)   [N],   e = d_ref - d converted to cm.
# min implication, max aggregation, centroid defuzzification; rule k maps
# input set k to output set k (NLI->NLO, NSI->NSO, IZ->OZ, PSI->PSO, PLI->PLO).
# A set is one breakpoint list shared by the three joints, or three lists
# (joints 1, 2, 3). Errata applied: NLI is [-47 -47 -2 -1] (the paper prints
# [-47 -47 -2 1]); the paper's second "Positive Small Input" is NSI.

universe: [-47.0, 47.0]   # cm (input: errors beyond it are clipped) and output units

output_gain: 1.0          # N per output unit (the paper does not say what the output drives)

# Defuzzification: null (default) = the exact centroid of the aggregate set.
# An integer N >= 2 = the centroid over N equally spaced samples of the output
# universe, sum(x_i mu(x_i)) / sum(mu(x_i)): MATLAB's Mamdani inference (the
# paper's MATLAB/Simulink) uses N = 101 (NumSamplePoints). Paper-trajectory RMSE
# per joint: exact 1.030 / 1.048 / 1.340 mm, 101 samples 1.098 / 1.110 / 1.533 mm.
output_samples: null

input_sets:               # joint position error, cm
  NLI: [-47.0, -47.0, -2.0, -1.0]   # trapezoid [a, b, c, d]
  NSI: [-2.0, -1.0, 0.0]            # triangle [a, b, c]
  IZ:                               # per joint: joint 3 is wider
    - [-0.2, 0.0, 0.2]
    - [-0.2, 0.0, 0.2]
    - [-0.3, 0.0, 0.3]
  PSI: [0.0, 1.0, 2.0]
  PLI: [1.0, 2.0, 47.0, 47.0]

output_sets:              # triangles [a, b, c], output units (x output_gain = N); ordered, disjoint
  NLO: [-47.0, -47.0, -46.0]
  NSO: [-24.5, -23.5, -22.5]
  OZ: [-0.5, 0.0, 0.5]
  PSO: [22.5, 23.5, 24.5]
  PLO: [46.0, 47.0, 47.0]
