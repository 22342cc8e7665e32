# Example sweep: 2 controllers x 2 scenarios, 4 seeds per cell (one batched
# evaluate call each), episodes cut to 10 s so that a cell takes a few seconds.
#   rise-formation sweep configs/sweeps/example.yaml --engine local --out sweep_out/example
#   rise-formation sweep configs/sweeps/example.yaml --engine ray   --out sweep_out/example_ray
# Keys: rise_formation_env.sweep.SweepSpec (unknown keys are errors).
name: example
seeds: "0-3"
scenarios: [paper_scenario1, paper_scenario2]
controllers: [nn_rise, nn]
variants: [stabilised]
overrides:
  max_cycles: 10000          # 10 s of the 40 s / 20 s episodes (dt = 1 ms)
