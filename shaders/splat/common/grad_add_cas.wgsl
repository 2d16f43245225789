// Gradient accumulation by compare-and-swap on the bits of an f32, for
// adapters without float atomics (core WGSL has none).

const SUBGROUP_SUM: bool = false;

@group(0) @binding(9) var<storage, read_write> v_projected: array<atomic<u32>>;

fn grad_add(i: u32, v: f32) {
    var old = atomicLoad(&v_projected[i]);
    loop {
        let r = atomicCompareExchangeWeak(&v_projected[i], old, bitcast<u32>(bitcast<f32>(old) + v));
        if r.exchanged {
            break;
        }
        old = r.old_value;
    }
}

// The ten values of one splat's gradient, in three vectors.
fn grad_push(at: u32, a: vec4<f32>, b: vec4<f32>, c: vec2<f32>, live: bool) {
    if live {
        for (var k = 0u; k < 4u; k++) {
            grad_add(at + k, a[k]);
            grad_add(at + 4u + k, b[k]);
        }
        grad_add(at + 8u, c.x);
        grad_add(at + 9u, c.y);
    }
}
