"""Programs built on the library: the demos and their clients, the benchmark, the soak and the
recording they share. Their console scripts and make targets keep their names."""
