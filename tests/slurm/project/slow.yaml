# A search whose every candidate takes 3 s (a `command` fitness that sleeps), so that its jobs are surely running
# when the Slurm tests cancel one (scancel) or interrupt the driver (Ctrl-C). Needs `--allow-commands`.
name: slurm-slow
seed: 5
stages:
  search:
    kind: pso
    params:
      fitness: { command: [sh, -c, 'while read -r line; do sleep 3; echo 0.5; done'], timeout_secs: 30 }
      goal: minimize
      dims: 2
      lower: -1
      upper: 1
      particles: 2
      iterations: 2
