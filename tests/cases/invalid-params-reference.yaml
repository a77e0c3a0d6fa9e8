params:
  samples: 10
stages:
  demos:
    kind: load_demos
    params: { files: "${params.folder}/*.csv" }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: "${params.sample}" }
