"""Robot models: the kinematic tree, model files (modified DH YAML, URDF, YAML over URDF), spatial algebra."""
