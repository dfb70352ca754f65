//! Training-time teachers: occupancy grid, A-star, waypoint teacher, route-shaping gate
