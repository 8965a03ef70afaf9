"""Reference meta-RL agents for mtbench (PEARL, Modular PEARL). Filled by later issues."""
