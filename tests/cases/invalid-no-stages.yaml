name: nothing
seed: -4
