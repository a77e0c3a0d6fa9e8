# A stage that asks for more cores than any node has: sbatch refuses it, and the run says so.
name: slurm-too-big
stages:
  demos:
    kind: load_demos
    params: { files: data/mouse-3/*.csv }
    resources: { cores: 4096 }
