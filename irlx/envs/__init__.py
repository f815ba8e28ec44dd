"""Built-in environments: the paper's grid world and mini-golf field."""
