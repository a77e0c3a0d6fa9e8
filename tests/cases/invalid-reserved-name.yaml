name: runs
stages:
  demos:
    kind: load_demos
    params: { files: "a/*.csv" }
