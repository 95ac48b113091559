"""N-panel UI (View3D > Sidebar > RoomRecon) and the Scene settings it shows."""
