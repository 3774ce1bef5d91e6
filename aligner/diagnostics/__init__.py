"""What an estimate says about itself: Fisher information and the Cramer-Rao bound, residual consistency, figures of merit."""
