"""Analysis of run output: reference solutions and measurements. Reads outputs; never touches the solver."""
