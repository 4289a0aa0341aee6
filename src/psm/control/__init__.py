"""Controllers of the fine legs: the paper's feedforward (Eq. 47-55)."""
