"""The shipped experiment plans (YAML): the paper's Tables 1-3 and their small variants."""
