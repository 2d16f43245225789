// The depth term of INRIA's depth regularisation: w · mean |1/D - 1/D*|
// over the pixels whose target depth D* is known, on the alpha-normalised
// expected depth D the rasterizer outputs. Inverse depth, as INRIA's, so
// the far field (where depth maps are least sure) weighs least. Adds
// d(loss)/dD into the depth slot of v_image, which the photometric loss
// wrote first; the backward pass takes it through the normalisation.
// CPU twin: DepthLoss::reference in src/splat/loss.rs.
//#include "common/grid.wgsl"

override WG: u32 = 256u;

struct DepthLossParams {
    pixels: u32,
    _pad: u32,
    // The term's weight, and weight / pixels.
    weight: f32,
    weight_over_count: f32,
}

@group(0) @binding(0) var<uniform> p: DepthLossParams;
@group(0) @binding(1) var<storage, read> depth: array<f32>;
@group(0) @binding(2) var<storage, read> target_depth: array<f32>;
@group(0) @binding(3) var<storage, read_write> v_image: array<f32>;
@group(0) @binding(4) var<storage, read_write> loss_map: array<f32>;

@compute @workgroup_size(WG)
fn depth_l1(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.pixels {
        return;
    }
    let d = depth[i];
    let t = target_depth[i];
    // Unknown targets (0, negative, NaN, inf) and undrawn pixels add
    // nothing; NaN fails every comparison.
    if !(t > 0.0 && t < 3.0e38 && d > 0.0 && d < 3.0e38) {
        loss_map[i] = 0.0;
        return;
    }
    let r = 1.0 / d - 1.0 / t;
    loss_map[i] = p.weight * abs(r);
    v_image[5u * i + 3u] += p.weight_over_count * sign(r) * (-1.0 / (d * d));
}
