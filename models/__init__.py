"""pi_tac and pi_vis: networks, configuration, training, evaluation, checkpoints and inference."""
