stages:
  demos:
    kind: load_demos
    params: { files: "../../experiments/data/mouse-3/*.csv" }
