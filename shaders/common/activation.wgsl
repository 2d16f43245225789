// Activation functions shared by kernels that fuse them. The codes are read
// by Rust from this file (see ops::Activation), so they are defined only here.
const ACT_NONE: u32 = 0u;
const ACT_RELU: u32 = 1u;
const ACT_GELU_ERF: u32 = 2u;
const ACT_GELU_TANH: u32 = 3u;
const ACT_SIGMOID: u32 = 4u;

// erf with |error| < 1.2e-7 (Numerical Recipes erfc, Chebyshev fit): WGSL has
// no erf, and PyTorch's exact GELU needs one accurate to f32.
fn erf_f32(x: f32) -> f32 {
    let z = abs(x);
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t * exp(-z * z - 1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418
        + t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587
        + t * (-0.82215223 + t * 0.17087277)))))))));
    return select(r - 1.0, 1.0 - r, x >= 0.0);
}

fn sigmoid_f32(x: f32) -> f32 {
    // Split by sign so exp never overflows.
    let e = exp(-abs(x));
    return select(e / (1.0 + e), 1.0 / (1.0 + e), x >= 0.0);
}

fn tanh_f32(x: f32) -> f32 {
    // tanh(x) = 1 - 2 / (exp(2x) + 1), clamped where it is exactly +-1 in f32.
    let c = clamp(x, -15.0, 15.0);
    return 1.0 - 2.0 / (exp(2.0 * c) + 1.0);
}

fn activate(x: f32, act: u32) -> f32 {
    switch act {
        case 1u: { return max(x, 0.0); }
        case 2u: { return 0.5 * x * (1.0 + erf_f32(x * 0.70710678118654752)); }
        case 3u: { return 0.5 * x * (1.0 + tanh_f32(0.79788456080286536 * (x + 0.044715 * x * x * x))); }
        case 4u: { return sigmoid_f32(x); }
        default: { return x; }
    }
}
