// Gradient accumulation by compare-and-swap on the bits of an f32, for
// adapters without float atomics (core WGSL has none).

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
