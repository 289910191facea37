# model-based: the exact Q and J of every policy (SPEC §3)
name: exact
