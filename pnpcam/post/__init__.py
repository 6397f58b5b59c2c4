"""Post-processing: one emitter, many dialects (declarative TOML in ``postprocessors/``)."""
