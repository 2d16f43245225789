// Spherical-harmonic colour up to degree 3 with INRIA's basis signs, and its
// derivative with respect to the (normalised) view direction. The CPU twin is
// src/splat/sh.rs.

const SH_C0: f32 = 0.28209479177387814;
const SH_C1: f32 = 0.4886025119029199;
const SH_C2_0: f32 = 1.0925484305920792;
const SH_C2_1: f32 = -1.0925484305920792;
const SH_C2_2: f32 = 0.31539156525252005;
const SH_C2_3: f32 = -1.0925484305920792;
const SH_C2_4: f32 = 0.5462742152960396;
const SH_C3_0: f32 = -0.5900435899266435;
const SH_C3_1: f32 = 2.890611442640554;
const SH_C3_2: f32 = -0.4570457994644658;
const SH_C3_3: f32 = 0.3731763325901154;
const SH_C3_4: f32 = -0.4570457994644658;
const SH_C3_5: f32 = 1.445305721320277;
const SH_C3_6: f32 = -0.5900435899266435;

// The basis function k (0..16) at the unit direction d.
fn sh_basis(k: u32, d: vec3<f32>) -> f32 {
    let x = d.x;
    let y = d.y;
    let z = d.z;
    switch k {
        case 0u: { return SH_C0; }
        case 1u: { return -SH_C1 * y; }
        case 2u: { return SH_C1 * z; }
        case 3u: { return -SH_C1 * x; }
        case 4u: { return SH_C2_0 * x * y; }
        case 5u: { return SH_C2_1 * y * z; }
        case 6u: { return SH_C2_2 * (2.0 * z * z - x * x - y * y); }
        case 7u: { return SH_C2_3 * x * z; }
        case 8u: { return SH_C2_4 * (x * x - y * y); }
        case 9u: { return SH_C3_0 * y * (3.0 * x * x - y * y); }
        case 10u: { return SH_C3_1 * x * y * z; }
        case 11u: { return SH_C3_2 * y * (4.0 * z * z - x * x - y * y); }
        case 12u: { return SH_C3_3 * z * (2.0 * z * z - 3.0 * x * x - 3.0 * y * y); }
        case 13u: { return SH_C3_4 * x * (4.0 * z * z - x * x - y * y); }
        case 14u: { return SH_C3_5 * z * (x * x - y * y); }
        default: { return SH_C3_6 * x * (x * x - 3.0 * y * y); }
    }
}

// d(basis k)/d(x, y, z) at the unit direction d (not projected onto the sphere).
fn sh_basis_grad(k: u32, d: vec3<f32>) -> vec3<f32> {
    let x = d.x;
    let y = d.y;
    let z = d.z;
    switch k {
        case 1u: { return vec3<f32>(0.0, -SH_C1, 0.0); }
        case 2u: { return vec3<f32>(0.0, 0.0, SH_C1); }
        case 3u: { return vec3<f32>(-SH_C1, 0.0, 0.0); }
        case 4u: { return SH_C2_0 * vec3<f32>(y, x, 0.0); }
        case 5u: { return SH_C2_1 * vec3<f32>(0.0, z, y); }
        case 6u: { return SH_C2_2 * vec3<f32>(-2.0 * x, -2.0 * y, 4.0 * z); }
        case 7u: { return SH_C2_3 * vec3<f32>(z, 0.0, x); }
        case 8u: { return SH_C2_4 * vec3<f32>(2.0 * x, -2.0 * y, 0.0); }
        case 9u: { return SH_C3_0 * vec3<f32>(6.0 * x * y, 3.0 * x * x - 3.0 * y * y, 0.0); }
        case 10u: { return SH_C3_1 * vec3<f32>(y * z, x * z, x * y); }
        case 11u: { return SH_C3_2 * vec3<f32>(-2.0 * x * y, 4.0 * z * z - x * x - 3.0 * y * y, 8.0 * y * z); }
        case 12u: { return SH_C3_3 * vec3<f32>(-6.0 * x * z, -6.0 * y * z, 6.0 * z * z - 3.0 * x * x - 3.0 * y * y); }
        case 13u: { return SH_C3_4 * vec3<f32>(4.0 * z * z - 3.0 * x * x - y * y, -2.0 * x * y, 8.0 * x * z); }
        case 14u: { return SH_C3_5 * vec3<f32>(2.0 * x * z, -2.0 * y * z, x * x - y * y); }
        case 15u: { return SH_C3_6 * vec3<f32>(3.0 * x * x - 3.0 * y * y, -6.0 * x * y, 0.0); }
        default: { return vec3<f32>(0.0); }
    }
}
