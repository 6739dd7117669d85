"""The docking task: environment, robot, scene and sensors."""
