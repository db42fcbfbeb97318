"""The HTTP service over the core engine, and the persistence both API and worker share."""
