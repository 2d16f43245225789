// Gradient accumulation with native f32 atomics (SHADER_FLOAT32_ATOMIC),
// one add per value per lane. grad_add_cas.wgsl is the same for adapters
// without float atomics, grad_add_subgroup.wgsl sums over the subgroup first.

const SUBGROUP_SUM: bool = false;

@group(0) @binding(9) var<storage, read_write> v_projected: array<atomic<f32>>;

// The ten values of one splat's gradient, in three vectors.
fn grad_push(at: u32, a: vec4<f32>, b: vec4<f32>, c: vec2<f32>, live: bool) {
    if live {
        for (var k = 0u; k < 4u; k++) {
            atomicAdd(&v_projected[at + k], a[k]);
            atomicAdd(&v_projected[at + 4u + k], b[k]);
        }
        atomicAdd(&v_projected[at + 8u], c.x);
        atomicAdd(&v_projected[at + 9u], c.y);
    }
}
