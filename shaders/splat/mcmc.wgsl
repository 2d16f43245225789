// gsplat's MCMCStrategy per step (Kheradmand et al. 2024): the opacity and
// scale regularisers' gradients (λ_o · mean σ(o), λ_s · mean exp(s)) added
// before Adam, and after it noise on the means of faint splats, shaped by
// each splat's covariance: Σ · n · sigmoid(-100 (σ(o) - 0.005)) · scale with
// n standard normal. Bound a chunk of splats at a time (`first` is its start).
//#include "common/grid.wgsl"
//#include "splat/common/quat.wgsl"

override WG: u32 = 256u;

struct McmcParams {
    n: u32,
    first: u32,
    seed: u32,
    step: u32,
    // λ_o / N and λ_s / (3 N).
    opacity_reg: f32,
    scale_reg: f32,
    // noise_lr × the means' learning rate.
    noise_scale: f32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: McmcParams;
@group(0) @binding(1) var<storage, read> opacity_logits: array<f32>;
@group(0) @binding(2) var<storage, read> log_scales: array<f32>;
@group(0) @binding(3) var<storage, read_write> v_opacity_logits: array<f32>;
@group(0) @binding(4) var<storage, read_write> v_log_scales: array<f32>;
@group(0) @binding(5) var<storage, read> quats: array<f32>;
@group(0) @binding(6) var<storage, read_write> means: array<f32>;

@compute @workgroup_size(WG)
fn regularise(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.n {
        return;
    }
    let o = 1.0 / (1.0 + exp(-opacity_logits[i]));
    v_opacity_logits[i] += p.opacity_reg * o * (1.0 - o);
    for (var k = 0u; k < 3u; k++) {
        v_log_scales[3u * i + k] += p.scale_reg * exp(log_scales[3u * i + k]);
    }
}

// PCG hash to a uniform in (0, 1).
fn uniform01(a: u32, b: u32, c: u32) -> f32 {
    var h = a * 747796405u + 2891336453u;
    h = ((h >> ((h >> 28u) + 4u)) ^ h) * 277803737u;
    h = (h >> 22u) ^ h;
    h ^= b * 0x9e3779b9u + (h << 6u) + (h >> 2u);
    h = h * 747796405u + c * 2891336453u;
    h = ((h >> ((h >> 28u) + 4u)) ^ h) * 277803737u;
    h = (h >> 22u) ^ h;
    return (f32(h >> 8u) + 0.5) / 16777216.0;
}

@compute @workgroup_size(WG)
fn noise(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.n {
        return;
    }
    let g = p.first + i;
    let o = 1.0 / (1.0 + exp(-opacity_logits[i]));
    let gate = 1.0 / (1.0 + exp(-100.0 * ((1.0 - o) - 0.995)));
    var z: vec3<f32>;
    for (var k = 0u; k < 3u; k++) {
        // Box-Muller.
        let u1 = uniform01(p.seed ^ g, p.step, 2u * k);
        let u2 = uniform01(p.seed ^ g, p.step, 2u * k + 1u);
        z[k] = sqrt(-2.0 * log(u1)) * cos(6.2831853 * u2);
    }
    let s = exp(vec3<f32>(log_scales[3u * i], log_scales[3u * i + 1u], log_scales[3u * i + 2u]));
    let q = normalize(vec4<f32>(quats[4u * i], quats[4u * i + 1u], quats[4u * i + 2u], quats[4u * i + 3u]));
    let r = quat_rotation(q);
    let m = r * mat3x3<f32>(vec3<f32>(s.x, 0.0, 0.0), vec3<f32>(0.0, s.y, 0.0), vec3<f32>(0.0, 0.0, s.z));
    let d = (m * transpose(m)) * z * (gate * p.noise_scale);
    if all(abs(d) < vec3<f32>(3.4e38)) {
        for (var k = 0u; k < 3u; k++) {
            means[3u * i + k] += d[k];
        }
    }
}
