# yaml-language-server: $schema=./schema.json
# The particle swarm on two standard test functions in 10 dimensions at 30 particles × 200 iterations, over ten
# seeds (`lfd table experiments/pso-benchmarks.yaml`): with the SPSO-2011 defaults, and with pyswarms' example
# constants (c1 = 0.5, c2 = 0.3, w = 0.9), to compare with pyswarms' GlobalBestPSO on the same budget
# (`benches/peers.py`). Rastrigin in ±5.12, Rosenbrock in [-5, 10]; both have minimum 0.
name: pso-benchmarks
description: PSO on Rastrigin-10D and Rosenbrock-10D, 30 particles x 200 iterations, SPSO-2011 vs pyswarms' constants, seeds 0-9
seed: 0
matrix:
  seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
stages:
  rastrigin:
    kind: pso
    params: { fitness: { benchmark: rastrigin }, dims: 10, lower: -5.12, upper: 5.12, particles: 30, iterations: 200 }
  rosenbrock:
    kind: pso
    params: { fitness: { benchmark: rosenbrock }, dims: 10, lower: -5, upper: 10, particles: 30, iterations: 200 }
  rastrigin_pyswarms_constants:
    kind: pso
    params:
      fitness: { benchmark: rastrigin }
      dims: 10
      lower: -5.12
      upper: 5.12
      particles: 30
      iterations: 200
      cognitive: 0.5
      social: 0.3
      inertia: 0.9
  rosenbrock_pyswarms_constants:
    kind: pso
    params:
      fitness: { benchmark: rosenbrock }
      dims: 10
      lower: -5
      upper: 10
      particles: 30
      iterations: 200
      cognitive: 0.5
      social: 0.3
      inertia: 0.9
