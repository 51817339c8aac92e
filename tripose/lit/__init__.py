"""Lightning glue: the training module and callbacks (the only Lightning code)."""
