name: unknown-keys
sead: 3
stages:
  demos:
    kind: load_demos
    parms: { files: "a/*.csv" }
