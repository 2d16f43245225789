// The rotation of a unit quaternion (w, x, y, z), column-major.

fn quat_rotation(n: vec4<f32>) -> mat3x3<f32> {
    let w = n.x;
    let x = n.y;
    let y = n.z;
    let z = n.w;
    // Column-major: the columns of the usual row-major rotation matrix.
    return mat3x3<f32>(
        vec3<f32>(1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)),
        vec3<f32>(2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x)),
        vec3<f32>(2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)),
    );
}
