# A demo with a NaN: `load_demos` fails in its job, and the driver must name the stage and the job.
name: slurm-failing
stages:
  demos:
    kind: load_demos
    params: { files: bad/*.csv }
