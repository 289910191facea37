# model-based: the exact Q and J of every policy (docs/reference.md §3)
name: exact
