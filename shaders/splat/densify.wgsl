// Statistics for densification, accumulated after each backward pass: per
// splat seen in the view, the norm of its 2D-mean gradient in NDC units
// (pixels scaled by W/2, H/2, as INRIA's viewspace gradient and gsplat's
// DefaultStrategy), how often it was seen, and its largest screen radius.
//#include "common/grid.wgsl"
//#include "splat/common/projected.wgsl"

override WG: u32 = 256u;

struct DensifyParams {
    n: u32,
    _pad: u32,
    half_width: f32,
    half_height: f32,
}

@group(0) @binding(0) var<uniform> p: DensifyParams;
@group(0) @binding(1) var<storage, read> projected: array<f32>;
@group(0) @binding(2) var<storage, read> v_projected: array<f32>;
// Per splat: gradient-norm sum, views seen, largest radius in pixels.
@group(0) @binding(3) var<storage, read_write> stats: array<f32>;

@compute @workgroup_size(WG)
fn accumulate(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.n {
        return;
    }
    let rx = projected[i * PROJECTED_STRIDE + 10u];
    let ry = projected[i * PROJECTED_STRIDE + 11u];
    if !(rx > 0.0 && ry > 0.0) {
        return;
    }
    let g = vec2<f32>(v_projected[i * V_PROJECTED_STRIDE], v_projected[i * V_PROJECTED_STRIDE + 1u]);
    let ndc = g * vec2<f32>(p.half_width, p.half_height);
    stats[3u * i] += length(ndc);
    stats[3u * i + 1u] += 1.0;
    stats[3u * i + 2u] = max(stats[3u * i + 2u], max(rx, ry));
}
