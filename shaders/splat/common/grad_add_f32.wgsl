// Gradient accumulation with native f32 atomics (SHADER_FLOAT32_ATOMIC).
// grad_add_cas.wgsl is the same function for adapters without them.

@group(0) @binding(9) var<storage, read_write> v_projected: array<atomic<f32>>;

fn grad_add(i: u32, v: f32) {
    atomicAdd(&v_projected[i], v);
}
