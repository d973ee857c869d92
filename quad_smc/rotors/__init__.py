"""The rotors as built: identification of k_i and alpha_i, stand logs, ESC throttle curves."""
