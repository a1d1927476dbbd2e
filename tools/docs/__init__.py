"""The docs site: its generated pages and the checks of its examples."""
