"""Applications above the library: the life cycle of a recipe's run (job wrapper, run directory, partial results)
and the paper report, which runs the recipes' experiments and reads their results; nothing below imports them."""
