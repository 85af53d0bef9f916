"""dodgelab."""
