// Dispatches of more than 65,535 workgroups fold into y (see ops::grid_1d);
// this recovers the linear invocation index.
fn linear_id(gid: vec3<u32>, nwg: vec3<u32>, wg_size: u32) -> u32 {
    return gid.x + gid.y * nwg.x * wg_size;
}
