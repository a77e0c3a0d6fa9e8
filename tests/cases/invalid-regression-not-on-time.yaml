# A reproduction follows time: a regression conditioned on another dimension cannot feed it.
stages:
  model:
    kind: load_gmm
    params: { file: model.json }
  gmr:
    kind: gmr
    inputs: { model: model/model }
    params: { inputs: [1], queries: [[0.1], [0.2]] }
  reproduction:
    kind: reproduce
    inputs: { regression: gmr/regression }
    params: { objects: { a: [0.0, 0.0] } }
