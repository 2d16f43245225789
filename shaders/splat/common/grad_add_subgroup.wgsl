// Gradient accumulation summed over the subgroup first (every lane holds
// the same splat at the same time), then one f32 atomic add per value by
// one lane: 8 (lavapipe) to 32 (NVIDIA) times fewer atomics, as gsplat sums
// over a warp before its atomics. Every lane must call grad_push, live or not.

const SUBGROUP_SUM: bool = true;

@group(0) @binding(9) var<storage, read_write> v_projected: array<atomic<f32>>;

// The ten values of one splat's gradient, in three vectors.
fn grad_push(at: u32, a: vec4<f32>, b: vec4<f32>, c: vec2<f32>, live: bool) {
    if !subgroupAny(live) {
        return;
    }
    let sa = subgroupAdd(a);
    let sb = subgroupAdd(b);
    let sc = subgroupAdd(c);
    // The first lane (naga has no subgroupElect).
    if subgroupExclusiveAdd(1u) == 0u {
        for (var k = 0u; k < 4u; k++) {
            atomicAdd(&v_projected[at + k], sa[k]);
            atomicAdd(&v_projected[at + 4u + k], sb[k]);
        }
        atomicAdd(&v_projected[at + 8u], sc.x);
        atomicAdd(&v_projected[at + 9u], sc.y);
    }
}
