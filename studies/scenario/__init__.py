"""The scenario model: what a study simulates (robot, laws, reference, horizon, scheme) and its inputs."""
