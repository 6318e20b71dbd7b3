"""Hardware drivers: thin facades over the Rust drivers of ``puj-io``."""
