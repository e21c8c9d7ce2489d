"""One run's training (DESIGN §1): the generation loop and what it needs before and around it."""
