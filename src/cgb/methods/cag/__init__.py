"""The change-aware grounder (CAG): verify memory by depth, search only where the room changed."""
