services:
  grindforce:
    build: .
    image: grindforce:latest
    command: ["grindforce", "simulate", "examples/nonlinear_ramp.json"]
