// Projection of splats through a pinhole camera (gsplat 1.5.3's
// fully_fused_projection with its CUDA culling), SH colour, tile counts (the
// tiles its ellipse reaches, splat/common/tile_cover.wgsl) and depth keys; and the backward pass of all of it. One invocation per splat.
// The parameter buffers are bound a chunk at a time (`first` is the chunk's
// first splat), so no binding exceeds the device's limit at any splat count;
// the per-splat outputs are indexed globally. CPU twin: src/splat/reference.rs.
//#include "common/grid.wgsl"
//#include "splat/common/sh.wgsl"
//#include "splat/common/projected.wgsl"
//#include "splat/common/quat.wgsl"
//#include "splat/common/tile_cover.wgsl"

override WG: u32 = 128u;

struct ProjectParams {
    // World-to-camera rotation rows and translation (w unused).
    rot0: vec4<f32>,
    rot1: vec4<f32>,
    rot2: vec4<f32>,
    trans: vec4<f32>,
    // Camera centre in the world (w unused).
    centre: vec4<f32>,
    // fx, fy, cx, cy (corner convention).
    focal: vec4<f32>,
    // Splats in this chunk, index of its first, image size.
    n: u32,
    first: u32,
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles_y: u32,
    // SH degree used and coefficients stored per splat and channel.
    degree: u32,
    coeffs: u32,
    near: f32,
    far: f32,
    eps2d: f32,
    alpha_threshold: f32,
    antialiased: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> p: ProjectParams;
@group(0) @binding(1) var<storage, read> means: array<f32>;
@group(0) @binding(2) var<storage, read> log_scales: array<f32>;
@group(0) @binding(3) var<storage, read> quats: array<f32>;
@group(0) @binding(4) var<storage, read> opacity_logits: array<f32>;
@group(0) @binding(5) var<storage, read> sh: array<f32>;
// Forward outputs.
@group(0) @binding(6) var<storage, read_write> projected: array<f32>;
@group(0) @binding(7) var<storage, read_write> tile_counts: array<u32>;
@group(0) @binding(8) var<storage, read_write> depth_keys: array<u32>;
// Backward: per splat d(projected) in, parameter gradients out (chunk-bound).
@group(0) @binding(9) var<storage, read> v_projected: array<f32>;
@group(0) @binding(10) var<storage, read_write> v_means: array<f32>;
@group(0) @binding(11) var<storage, read_write> v_log_scales: array<f32>;
@group(0) @binding(12) var<storage, read_write> v_quats: array<f32>;
@group(0) @binding(13) var<storage, read_write> v_opacity_logits: array<f32>;
@group(0) @binding(14) var<storage, read_write> v_sh: array<f32>;

fn store_projected(g: u32, o: Projected) {
    let at = g * PROJECTED_STRIDE;
    projected[at] = o.mean2d.x;
    projected[at + 1u] = o.mean2d.y;
    projected[at + 2u] = o.depth;
    projected[at + 3u] = o.conic.x;
    projected[at + 4u] = o.conic.y;
    projected[at + 5u] = o.conic.z;
    projected[at + 6u] = o.opacity;
    projected[at + 7u] = o.color.x;
    projected[at + 8u] = o.color.y;
    projected[at + 9u] = o.color.z;
    projected[at + 10u] = o.radius.x;
    projected[at + 11u] = o.radius.y;
}

fn load_projected(g: u32) -> Projected {
    let at = g * PROJECTED_STRIDE;
    var o: Projected;
    o.mean2d = vec2<f32>(projected[at], projected[at + 1u]);
    o.depth = projected[at + 2u];
    o.conic = vec3<f32>(projected[at + 3u], projected[at + 4u], projected[at + 5u]);
    o.opacity = projected[at + 6u];
    o.color = vec3<f32>(projected[at + 7u], projected[at + 8u], projected[at + 9u]);
    o.radius = vec2<f32>(projected[at + 10u], projected[at + 11u]);
    return o;
}

fn load_v_projected(g: u32) -> VProjected {
    let at = g * V_PROJECTED_STRIDE;
    var v: VProjected;
    v.mean2d = vec2<f32>(v_projected[at], v_projected[at + 1u]);
    v.conic = vec3<f32>(v_projected[at + 2u], v_projected[at + 3u], v_projected[at + 4u]);
    v.opacity = v_projected[at + 5u];
    v.color = vec3<f32>(v_projected[at + 6u], v_projected[at + 7u], v_projected[at + 8u]);
    v.depth = v_projected[at + 9u];
    return v;
}

fn world_to_camera() -> mat3x3<f32> {
    // Columns of W from its rows.
    return transpose(mat3x3<f32>(p.rot0.xyz, p.rot1.xyz, p.rot2.xyz));
}

struct Splat {
    mean: vec3<f32>,
    scale: vec3<f32>,
    quat: vec4<f32>,
    logit: f32,
}

fn load_splat(i: u32) -> Splat {
    var s: Splat;
    s.mean = vec3<f32>(means[3u * i], means[3u * i + 1u], means[3u * i + 2u]);
    s.scale = exp(vec3<f32>(log_scales[3u * i], log_scales[3u * i + 1u], log_scales[3u * i + 2u]));
    s.quat = vec4<f32>(quats[4u * i], quats[4u * i + 1u], quats[4u * i + 2u], quats[4u * i + 3u]);
    s.logit = opacity_logits[i];
    return s;
}

// The clamp of the projection Jacobian's x/z and y/z (gsplat: 0.3 tan(fov)
// beyond the image), with which side clamped.
struct Lims {
    lo: vec2<f32>,
    hi: vec2<f32>,
}

fn lims() -> Lims {
    let w = f32(p.width);
    let h = f32(p.height);
    let tan_fov = vec2<f32>(0.5 * w / p.focal.x, 0.5 * h / p.focal.y);
    var l: Lims;
    l.lo = -(vec2<f32>(p.focal.z / p.focal.x, p.focal.w / p.focal.y) + 0.3 * tan_fov);
    l.hi = vec2<f32>((w - p.focal.z) / p.focal.x, (h - p.focal.w) / p.focal.y) + 0.3 * tan_fov;
    return l;
}

// False for NaN and ±inf (comparisons with NaN are false).
fn finite3(v: vec3<f32>) -> bool {
    return all(abs(v) <= vec3<f32>(3.4028235e38));
}

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

@compute @workgroup_size(WG)
fn project_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.n {
        return;
    }
    let g = p.first + i;
    var out: Projected;
    tile_counts[g] = 0u;
    depth_keys[g] = 0xffffffffu;
    store_projected(g, out);
    let s = load_splat(i);
    let wc = world_to_camera();
    let pc = wc * s.mean + p.trans.xyz;
    out.depth = pc.z;
    // Written so that NaN fails every test and is culled.
    if !(pc.z > p.near && pc.z < p.far) {
        store_projected(g, out);
        return;
    }
    let r = quat_rotation(normalize(s.quat));
    let m = r * mat3x3<f32>(vec3<f32>(s.scale.x, 0.0, 0.0), vec3<f32>(0.0, s.scale.y, 0.0), vec3<f32>(0.0, 0.0, s.scale.z));
    let cov = wc * (m * transpose(m)) * transpose(wc);
    let l = lims();
    let z = pc.z;
    let t = z * clamp(pc.xy / z, l.lo, l.hi);
    let j0 = vec3<f32>(p.focal.x / z, 0.0, -p.focal.x * t.x / (z * z));
    let j1 = vec3<f32>(0.0, p.focal.y / z, -p.focal.y * t.y / (z * z));
    let c00 = dot(j0, cov * j0);
    let c01 = dot(j0, cov * j1);
    let c11 = dot(j1, cov * j1);
    let det_raw = c00 * c11 - c01 * c01;
    let a = c00 + p.eps2d;
    let b = c01;
    let c = c11 + p.eps2d;
    let det = a * c - b * b;
    if !(det > 0.0) {
        store_projected(g, out);
        return;
    }
    var opacity = sigmoid(s.logit);
    if p.antialiased != 0u {
        opacity *= sqrt(max(det_raw / det, 0.0));
    }
    if !(opacity >= p.alpha_threshold) {
        store_projected(g, out);
        return;
    }
    var extent = 3.33;
    if p.alpha_threshold > 0.0 {
        extent = min(3.33, sqrt(2.0 * log(opacity / p.alpha_threshold)));
    }
    let radius = ceil(extent * sqrt(vec2<f32>(a, c)));
    let mean2d = vec2<f32>(p.focal.x * pc.x / z + p.focal.z, p.focal.y * pc.y / z + p.focal.w);
    let size = vec2<f32>(f32(p.width), f32(p.height));
    if !(all(mean2d + radius > vec2<f32>(0.0)) && all(mean2d - radius < size)) {
        store_projected(g, out);
        return;
    }
    // Colour: SH + 0.5, clamped at 0.
    let dir = normalize(s.mean - p.centre.xyz);
    let k_used = (p.degree + 1u) * (p.degree + 1u);
    var rgb = vec3<f32>(0.5);
    for (var k = 0u; k < k_used; k++) {
        let at = (i * p.coeffs + k) * 3u;
        rgb += sh_basis(k, dir) * vec3<f32>(sh[at], sh[at + 1u], sh[at + 2u]);
    }
    let conic = vec3<f32>(c / det, -b / det, a / det);
    // Poison (an infinite SH coefficient, an overflowing conic) is culled
    // rather than drawn.
    if !(finite3(rgb) && finite3(conic) && finite3(vec3<f32>(mean2d, opacity))) {
        store_projected(g, out);
        return;
    }
    out.mean2d = mean2d;
    out.conic = conic;
    out.opacity = opacity;
    out.color = max(rgb, vec3<f32>(0.0));
    out.radius = radius;
    store_projected(g, out);
    let tmin = clamp(floor((mean2d - radius) / 16.0), vec2<f32>(0.0), vec2<f32>(f32(p.tiles_x), f32(p.tiles_y)));
    let tmax = clamp(ceil((mean2d + radius) / 16.0), vec2<f32>(0.0), vec2<f32>(f32(p.tiles_x), f32(p.tiles_y)));
    let limit = cover_limit(opacity, p.alpha_threshold);
    var count = 0u;
    for (var ty = u32(tmin.y); ty < u32(tmax.y); ty++) {
        for (var tx = u32(tmin.x); tx < u32(tmax.x); tx++) {
            count += select(0u, 1u, tile_reached(mean2d, conic, limit, vec2<u32>(tx, ty)));
        }
    }
    tile_counts[g] = count;
    depth_keys[g] = bitcast<u32>(z);
}

// d(loss)/d(parameters) from d(loss)/d(projected): the chain rule of
// project_forward, written out (the derivation is in src/splat/project.rs).
@compute @workgroup_size(WG)
fn project_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.n {
        return;
    }
    let g = p.first + i;
    let k_stored = p.coeffs;
    for (var k = 0u; k < 3u; k++) {
        v_means[3u * i + k] = 0.0;
        v_log_scales[3u * i + k] = 0.0;
    }
    for (var k = 0u; k < 4u; k++) {
        v_quats[4u * i + k] = 0.0;
    }
    v_opacity_logits[i] = 0.0;
    for (var k = 0u; k < k_stored * 3u; k++) {
        v_sh[i * k_stored * 3u + k] = 0.0;
    }
    let proj = load_projected(g);
    if !(proj.radius.x > 0.0 && proj.radius.y > 0.0) {
        return;
    }
    let v = load_v_projected(g);
    let s = load_splat(i);
    let wc = world_to_camera();
    let pc = wc * s.mean + p.trans.xyz;
    let qn = normalize(s.quat);
    let r = quat_rotation(qn);
    let sm = mat3x3<f32>(vec3<f32>(s.scale.x, 0.0, 0.0), vec3<f32>(0.0, s.scale.y, 0.0), vec3<f32>(0.0, 0.0, s.scale.z));
    let m = r * sm;
    let cov_w = m * transpose(m);
    let cov = wc * cov_w * transpose(wc);
    let l = lims();
    let z = pc.z;
    let ratio = pc.xy / z;
    let t = z * clamp(ratio, l.lo, l.hi);
    let clamped = (ratio < l.lo) | (ratio > l.hi);
    let fx = p.focal.x;
    let fy = p.focal.y;
    let j0 = vec3<f32>(fx / z, 0.0, -fx * t.x / (z * z));
    let j1 = vec3<f32>(0.0, fy / z, -fy * t.y / (z * z));
    let c00 = dot(j0, cov * j0);
    let c01 = dot(j0, cov * j1);
    let c11 = dot(j1, cov * j1);
    let det_raw = c00 * c11 - c01 * c01;
    let a = c00 + p.eps2d;
    let b = c01;
    let c = c11 + p.eps2d;
    let det = a * c - b * b;

    // Opacity (and the antialiasing compensation).
    let sig = sigmoid(s.logit);
    var comp = 1.0;
    if p.antialiased != 0u {
        comp = sqrt(max(det_raw / det, 0.0));
    }
    v_opacity_logits[i] = v.opacity * comp * sig * (1.0 - sig);
    // d loss / d (c00, c01, c11), the raw 2D covariance.
    var g00 = 0.0;
    var g01 = 0.0;
    var g11 = 0.0;
    if p.antialiased != 0u && det_raw > 0.0 {
        let v_comp = v.opacity * sig;
        let k = 0.5 * comp * v_comp;
        // comp = sqrt(det_raw / det): d comp = comp/2 (d det_raw / det_raw - d det / det).
        g00 += k * (c11 / det_raw - c / det);
        g11 += k * (c00 / det_raw - a / det);
        g01 += k * (-2.0 * c01 / det_raw + 2.0 * b / det);
    }
    // Conic (C/det, -B/det, A/det) = inverse of [[A, B], [B, C]]:
    // dΣ = -Σ⁻¹ G Σ⁻¹ with G the (symmetrised) conic gradient.
    let ca = proj.conic.x;
    let cb = proj.conic.y;
    let cc = proj.conic.z;
    let ga = v.conic.x;
    let gb = 0.5 * v.conic.y;
    let gc = v.conic.z;
    // (Σ⁻¹ G Σ⁻¹) for symmetric 2x2 matrices.
    let m00 = ca * ga + cb * gb;
    let m01 = ca * gb + cb * gc;
    let m10 = cb * ga + cc * gb;
    let m11 = cb * gb + cc * gc;
    let s00 = m00 * ca + m01 * cb;
    let s01 = m00 * cb + m01 * cc;
    let s11 = m10 * cb + m11 * cc;
    g00 -= s00;
    g11 -= s11;
    g01 -= 2.0 * s01;
    // cov2d = J Σc Jᵀ: dΣc = Jᵀ G2 J, dJ = 2 G2 J Σc, G2 = [[g00, g01/2], [g01/2, g11]].
    let jac = mat3x2<f32>(vec2<f32>(j0.x, j1.x), vec2<f32>(j0.y, j1.y), vec2<f32>(j0.z, j1.z));
    let g2 = mat2x2<f32>(vec2<f32>(g00, 0.5 * g01), vec2<f32>(0.5 * g01, g11));
    let v_cov = transpose(jac) * g2 * jac;
    let v_j = 2.0 * g2 * jac * cov;
    // J entries: (0,0) fx/z, (0,2) -fx tx/z², (1,1) fy/z, (1,2) -fy ty/z².
    var v_pc = vec3<f32>(0.0);
    v_pc.z += v_j[0].x * (-fx / (z * z)) + v_j[1].y * (-fy / (z * z));
    v_pc.z += v_j[2].x * (2.0 * fx * t.x / (z * z * z)) + v_j[2].y * (2.0 * fy * t.y / (z * z * z));
    let v_t = vec2<f32>(v_j[2].x * (-fx / (z * z)), v_j[2].y * (-fy / (z * z)));
    // t = x (unclamped) or z * limit (clamped: no gradient to x, limit to z).
    if clamped.x {
        v_pc.z += v_t.x * t.x / z;
    } else {
        v_pc.x += v_t.x;
    }
    if clamped.y {
        v_pc.z += v_t.y * t.y / z;
    } else {
        v_pc.y += v_t.y;
    }
    // mean2d = f · xy / z + c, and the depth output.
    v_pc.x += v.mean2d.x * fx / z;
    v_pc.y += v.mean2d.y * fy / z;
    v_pc.z -= (v.mean2d.x * fx * pc.x + v.mean2d.y * fy * pc.y) / (z * z);
    v_pc.z += v.depth;
    // Σc = W Σ Wᵀ, pc = W m + t.
    let v_cov_w = transpose(wc) * v_cov * wc;
    var v_mean = transpose(wc) * v_pc;
    // Σ = M Mᵀ with M = R S: dM = 2 dΣ M (dΣ symmetric).
    let v_m = 2.0 * v_cov_w * m;
    let v_r = v_m * sm;
    let v_scale = vec3<f32>(dot(r[0], v_m[0]), dot(r[1], v_m[1]), dot(r[2], v_m[2]));
    let v_log = v_scale * s.scale;
    // R(q) for the normalised q = (w, x, y, z); G[row][col] = v_r[col][row].
    let w = qn.x;
    let x = qn.y;
    let y = qn.z;
    let zq = qn.w;
    let g_00 = v_r[0].x;
    let g_01 = v_r[1].x;
    let g_02 = v_r[2].x;
    let g_10 = v_r[0].y;
    let g_11 = v_r[1].y;
    let g_12 = v_r[2].y;
    let g_20 = v_r[0].z;
    let g_21 = v_r[1].z;
    let g_22 = v_r[2].z;
    let v_qn = 2.0 * vec4<f32>(
        -zq * g_01 + y * g_02 + zq * g_10 - x * g_12 - y * g_20 + x * g_21,
        y * g_01 + zq * g_02 + y * g_10 - 2.0 * x * g_11 - w * g_12 + zq * g_20 + w * g_21 - 2.0 * x * g_22,
        -2.0 * y * g_00 + x * g_01 + w * g_02 + x * g_10 + zq * g_12 - w * g_20 + zq * g_21 - 2.0 * y * g_22,
        -2.0 * zq * g_00 - w * g_01 + x * g_02 + w * g_10 - 2.0 * zq * g_11 + y * g_12 + x * g_20 + y * g_21,
    );
    let v_q = (v_qn - qn * dot(qn, v_qn)) / length(s.quat);
    // Colour = max(SH + 0.5, 0): coefficients, and the mean through the view direction.
    let dv = s.mean - p.centre.xyz;
    let dir = normalize(dv);
    let k_used = (p.degree + 1u) * (p.degree + 1u);
    var raw = vec3<f32>(0.5);
    for (var k = 0u; k < k_used; k++) {
        let at = (i * p.coeffs + k) * 3u;
        raw += sh_basis(k, dir) * vec3<f32>(sh[at], sh[at + 1u], sh[at + 2u]);
    }
    let v_rgb = select(vec3<f32>(0.0), v.color, raw > vec3<f32>(0.0));
    var v_dir = vec3<f32>(0.0);
    for (var k = 0u; k < k_used; k++) {
        let at = (i * p.coeffs + k) * 3u;
        let basis = sh_basis(k, dir);
        v_sh[at] = basis * v_rgb.x;
        v_sh[at + 1u] = basis * v_rgb.y;
        v_sh[at + 2u] = basis * v_rgb.z;
        let coeff = vec3<f32>(sh[at], sh[at + 1u], sh[at + 2u]);
        v_dir += dot(coeff, v_rgb) * sh_basis_grad(k, dir);
    }
    // d normalize(v) = (I - n nᵀ) / |v|.
    v_mean += (v_dir - dir * dot(dir, v_dir)) / length(dv);
    for (var k = 0u; k < 3u; k++) {
        v_means[3u * i + k] = v_mean[k];
        v_log_scales[3u * i + k] = v_log[k];
    }
    for (var k = 0u; k < 4u; k++) {
        v_quats[4u * i + k] = v_q[k];
    }
}
