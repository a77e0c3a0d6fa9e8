name: "my experiment"
stages:
  "gmm/2":
    kind: load_demos
    params: { files: "a/*.csv" }
  2nd:
    kind: load_demos
    params: { files: "a/*.csv" }
