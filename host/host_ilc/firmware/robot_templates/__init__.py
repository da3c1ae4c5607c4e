"""Starting robot configurations (``host-ilc config init``): one commented TOML per amplifier output."""
