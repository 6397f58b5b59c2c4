"""Machine profiles (declarative TOML in ``machines/``)."""
