"""The object's shape: mesh loading, hull and mass properties, collision, convex decomposition."""
