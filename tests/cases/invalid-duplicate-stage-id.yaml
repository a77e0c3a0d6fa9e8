stages:
  demos:
    kind: load_demos
    params: { files: "a/*.csv" }
  demos:
    kind: load_demos
    params: { files: "b/*.csv" }
