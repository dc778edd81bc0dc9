"""Running simulations: the compiled law simulators, pending runs, the step-halving and order studies."""
