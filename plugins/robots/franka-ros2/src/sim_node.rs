//! The simulated Franka node (next commit).
