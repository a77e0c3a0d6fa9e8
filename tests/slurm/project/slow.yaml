# A search whose every candidate takes 8 s (a `command` fitness that sleeps), so that its jobs are surely running
# when the Slurm tests cancel one (scancel) or interrupt the driver (Ctrl-C), even on a loaded machine. The same
# scancel kills the `sleep`, and the loop goes on to print 0.5: lfd must not take that answer (nor report the job
# done).
# Needs `--allow-commands`.
name: slurm-slow
seed: 5
stages:
  search:
    kind: pso
    params:
      fitness: { command: [sh, -c, 'while read -r line; do sleep 8; echo 0.5; done'], timeout_secs: 30 }
      goal: minimize
      dims: 2
      lower: -1
      upper: 1
      particles: 2
      iterations: 2
