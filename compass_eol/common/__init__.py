"""Helpers every room uses and that belong to none: whole-file writes and checked reads (fileio), the
strict TOML checker (toml_table), and the files shipped with the package found by name (shipped)."""
