"""Robot descriptions, installed as the data package ``lccfw.robots`` (one folder per robot)."""
