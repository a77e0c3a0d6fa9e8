# A sweep of 8 variants (gmm.components 1..8) over the mouse demos, for the Slurm tests: run locally and through
# Slurm, the lock files must be identical.
name: slurm-sweep-8
seed: 3
matrix:
  gmm.components: [1, 2, 3, 4, 5, 6, 7, 8]
stages:
  demos:
    kind: load_demos
    params: { files: data/mouse-3/*.csv }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: 100, method: resample }
  constraints:
    kind: task_constraints
    inputs: { demos: aligned/demos }
    params: { objects: [file, bin] }
  gmm:
    kind: gmm
    inputs: { constraints: constraints/constraints }
    params: { components: 8 }
    resources: { cores: 1, memory: 512M, time: 10m }
  gmr:
    kind: gmr
    inputs: { model: gmm/model }
    params: { samples: 100 }
