"""Applications above the library: the recipes' experiment bodies and the paper report (they run trainers and
read results; nothing below imports them)."""
