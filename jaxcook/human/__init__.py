"""Human data: loading the 2019 trials, behaviour cloning."""
