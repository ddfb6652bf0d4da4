"""Controllers, observers, filters and the nominal model."""
