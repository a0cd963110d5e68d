"""Configuration files: strict TOML reading (``toml_file``), typed tables (``table``), size
limits (``limits``). One mechanism for every TOML file rvops reads (docs/architecture.md)."""
