"""Device drivers of puj: thin facades over the Rust drivers of ``puj-io``."""
