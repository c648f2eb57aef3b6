"""Importers of real data (ROS bags, folders) into the sequence format."""
