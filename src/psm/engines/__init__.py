"""Engine adapters: one module per engine, each importing only its engine and the core."""
