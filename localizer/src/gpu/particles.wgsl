// Particle scoring on the GPU, three passes per batch of particles:
//   draw:   one workgroup per run of points (one chunk at its level of detail, culled on the
//           CPU for one particle); each point projected, its splat resolved in the particle's
//           z-buffer by atomicMax of the inverted depth key (nearest wins, in any order);
//   draw_patches: one workgroup per run of patches (one chunk's, for one particle);
//           each patch's rows shared among the lanes, its pixels resolved the same way;
//   reduce: one workgroup per particle; its image, holes between drawn pixels closed,
//           counted against the segmentation into per-class segmentation, rendering and
//           intersection counts (96 numbers back).
// Every step mirrors `render::draw` and `score::confusion` operation for operation.

struct Params {
    width: u32,
    height: u32,
    max_size: i32,
    distorted: u32,
    fx: f32,
    fy: f32,
    cx: f32,        // principal point + 0.5 (pixel edges)
    cy: f32,
    near_m: f32,
    max_range_m: f32,
    key_scale: f32, // depth steps per metre
    run_count: u32,
    k1: f32,
    k2: f32,
    p1: f32,
    p2: f32,
    k3: f32,
    groups_x: u32,  // workgroups per row of the draw dispatch
    unlabeled: u32,
    ignored: u32,
    widest_r2: f32, // the frustum's widest ray (`render::widest_ray_r2`)
    patch_run_count: u32,
    patch_groups_x: u32, // workgroups per row of the patch dispatch
};

// A particle's camera in the view frame: its axes (x right, y down, z forward) and centre.
struct Pose {
    ax: vec4<f32>,
    ay: vec4<f32>,
    az: vec4<f32>,
    center: vec4<f32>,
};

// Points [start, end) drawn for particle `particle`, splats `size_scale / z` pixels wide.
struct Run {
    particle: u32,
    start: u32,
    end: u32,
    size_scale: f32,
};

const CLASS_SLOTS: u32 = 32u;
const SHIFT: f32 = 1048576.0;

@group(0) @binding(0) var<uniform> params: Params;
// x, y, z (f32 bits) and class (low byte; bit 8 set on the ground) of each point of the view.
@group(0) @binding(1) var<storage, read> points: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read> poses: array<Pose>;
@group(0) @binding(3) var<storage, read> runs: array<Run>;
@group(0) @binding(4) var<storage, read_write> zbuffer: array<atomic<u32>>;

// floor(x) exactly as the CPU computes it (shift, truncate, shift back).
fn floor_i32(x: f32) -> i32 {
    return i32(clamp(x, -SHIFT, SHIFT) + SHIFT) - 1048576;
}

@compute @workgroup_size(64)
fn draw(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) lane: u32) {
    let r = group.y * params.groups_x + group.x;
    if (r >= params.run_count) {
        return;
    }
    let run = runs[r];
    let pose = poses[run.particle];
    let w = i32(params.width);
    let h = i32(params.height);
    let image = run.particle * params.width * params.height;
    for (var i = run.start + lane; i < run.end; i += 64u) {
        let p = points[i];
        let rel = vec3<f32>(
            bitcast<f32>(p.x) - pose.center.x,
            bitcast<f32>(p.y) - pose.center.y,
            bitcast<f32>(p.z) - pose.center.z,
        );
        let z = pose.az.x * rel.x + pose.az.y * rel.y + pose.az.z * rel.z;
        if (!(z > params.near_m && z <= params.max_range_m)) {
            continue;
        }
        // (Division is exact on lavapipe; a GPU whose reciprocal is an ulp off may flip a
        // rare pixel on an edge. A Newton step does not help: WGSL's fma need not be fused.)
        let inv_z = 1.0 / z;
        var x = (pose.ax.x * rel.x + pose.ax.y * rel.y + pose.ax.z * rel.z) * inv_z;
        var y = (pose.ay.x * rel.x + pose.ay.y * rel.y + pose.ay.z * rel.z) * inv_z;
        if (params.distorted != 0u) {
            let r2 = x * x + y * y;
            // A ray wider than the frustum's widest, which the lens model may fold back into
            // the image, is not drawn.
            if (!(r2 <= params.widest_r2)) {
                continue;
            }
            let radial = 1.0 + r2 * (params.k1 + r2 * (params.k2 + r2 * params.k3));
            let xd = x * radial + 2.0 * params.p1 * x * y + params.p2 * (r2 + 2.0 * x * x);
            let yd = y * radial + params.p1 * (r2 + 2.0 * y * y) + 2.0 * params.p2 * x * y;
            x = xd;
            y = yd;
        }
        // A point on the ground (bit 8 of its word) is foreshortened by the sine of the ray's
        // depression: its splat is that much shorter than wide.
        let flat = f32((p.w >> 8u) & 1u);
        let sine = min(max(-rel.z * inv_z, 0.0), 1.0);
        let tall = 1.0 - flat * (1.0 - sine);
        // The splat: the pixels whose centres lie in the point's footprint.
        let size_px = run.size_scale * inv_z;
        let half_w = 0.5 * min(size_px, f32(params.max_size));
        let half_h = half_w * tall;
        let xe = params.fx * x + params.cx;
        let ye = params.fy * y + params.cy;
        let u0 = floor_i32(xe - half_w + 0.5);
        let v0 = floor_i32(ye - half_h + 0.5);
        let size = max(floor_i32(xe + half_w - 0.5) - u0 + 1, 0);
        let rows = max(floor_i32(ye + half_h - 0.5) - v0 + 1, 0);
        if (size == 0 || rows == 0 || u0 + size <= 0 || u0 >= w || v0 + rows <= 0 || v0 >= h) {
            continue;
        }
        let point_class = p.w & 0xFFu;
        let key = (min(u32(z * params.key_scale), 0xFFFFFFu) << 8u) | point_class;
        let inverted = ~key;
        for (var v = max(v0, 0); v < min(v0 + rows, h); v += 1) {
            let row = image + u32(v * w);
            for (var u = max(u0, 0); u < min(u0 + size, w); u += 1) {
                atomicMax(&zbuffer[row + u32(u)], inverted);
            }
        }
    }
}

// Per patch three words: its first corner (f32 bits, view frame) and class, then its two
// sides (f32 bits).
@group(0) @binding(8) var<storage, read> patches: array<vec4<u32>>;
// Patches [start, end) drawn for particle `particle` (`size_scale` unused).
@group(0) @binding(9) var<storage, read> patch_runs: array<Run>;

fn to_camera(pose: Pose, v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(
        pose.ax.x * v.x + pose.ax.y * v.y + pose.ax.z * v.z,
        pose.ay.x * v.x + pose.ay.y * v.y + pose.ay.z * v.z,
        pose.az.x * v.x + pose.az.y * v.y + pose.az.z * v.z,
    );
}

// Draws patch `k` for `pose` into the z-buffer at `image`, its rows from `lane` in steps of
// 64: operation for operation as `render::patch::draw_patch`.
fn draw_patch(k: u32, pose: Pose, image: u32, lane: u32) {
    let corner_words = patches[3u * k];
    let side_u = bitcast<vec3<f32>>(patches[3u * k + 1u].xyz);
    let side_v = bitcast<vec3<f32>>(patches[3u * k + 2u].xyz);
    let patch_class = corner_words.w & 0xFFu;
    let first = bitcast<vec3<f32>>(corner_words.xyz) - pose.center.xyz;
    let q = to_camera(pose, first);
    let along_x = to_camera(pose, side_u);
    let along_y = to_camera(pose, side_v);
    var corners = array<vec3<f32>, 4>(q, q + along_x, (q + along_x) + along_y, q + along_y);
    var nearest = corners[0].z;
    var farthest = corners[0].z;
    for (var c = 1; c < 4; c += 1) {
        nearest = min(nearest, corners[c].z);
        farthest = max(farthest, corners[c].z);
    }
    let near_m = params.near_m;
    if (farthest < near_m || nearest > params.max_range_m) {
        return;
    }
    // Clipped to the near plane, projected (pixel p's centre at p + 0.5).
    var image_xy: array<vec2<f32>, 5>;
    var n = 0;
    for (var c = 0; c < 4; c += 1) {
        let a = corners[c];
        let b = corners[(c + 1) % 4];
        if (a.z >= near_m) {
            let inverse = 1.0 / a.z;
            image_xy[n] = vec2<f32>(params.fx * a.x * inverse + params.cx, params.fy * a.y * inverse + params.cy);
            n += 1;
        }
        if (nearest < near_m && (a.z >= near_m) != (b.z >= near_m)) {
            let t = (near_m - a.z) / (b.z - a.z);
            let p = a + t * (b - a);
            let inverse = 1.0 / p.z;
            image_xy[n] = vec2<f32>(params.fx * p.x * inverse + params.cx, params.fy * p.y * inverse + params.cy);
            n += 1;
        }
    }
    if (n < 3) {
        return;
    }
    var low = image_xy[0];
    var high = image_xy[0];
    for (var c = 1; c < n; c += 1) {
        low = min(low, image_xy[c]);
        high = max(high, image_xy[c]);
    }
    let w = i32(params.width);
    let h = i32(params.height);
    let first_row = max(ceil(low.y - 0.5), 0.0);
    let last_row = min(floor(high.y - 0.5), f32(h - 1));
    if (high.x < 0.5 || low.x > f32(w) - 0.5 || first_row > last_row) {
        return;
    }
    // The inverse depth, affine in the pixel coordinates over the plane.
    let normal_view = vec3<f32>(
        side_u.y * side_v.z - side_u.z * side_v.y,
        side_u.z * side_v.x - side_u.x * side_v.z,
        side_u.x * side_v.y - side_u.y * side_v.x,
    );
    let normal = to_camera(pose, normal_view);
    let k_plane = normal_view.x * first.x + normal_view.y * first.y + normal_view.z * first.z;
    let normal2 = normal_view.x * normal_view.x + normal_view.y * normal_view.y + normal_view.z * normal_view.z;
    if (k_plane * k_plane < 1e-8 * normal2) {
        return;
    }
    let per_x = normal.x / (params.fx * k_plane);
    let per_y = normal.y / (params.fy * k_plane);
    let constant = ((normal.z - normal.x * params.cx / params.fx) - normal.y * params.cy / params.fy) / k_plane;
    // Its edges: upper and lower y, x at the upper, x's change per row.
    var edges: array<vec4<f32>, 5>;
    var m = 0;
    for (var e = 0; e < n; e += 1) {
        let a = image_xy[e];
        let b = image_xy[(e + 1) % n];
        if (a.y == b.y) {
            continue;
        }
        var top = a;
        var bottom = b;
        if (!(a.y < b.y)) {
            top = b;
            bottom = a;
        }
        edges[m] = vec4<f32>(top.y, bottom.y, top.x, (bottom.x - top.x) / (bottom.y - top.y));
        m += 1;
    }
    for (var v = i32(first_row) + i32(lane); v <= i32(last_row); v += 64) {
        let y = f32(v) + 0.5;
        var left = 3.4028235e38;
        var right = -3.4028235e38;
        for (var e = 0; e < m; e += 1) {
            let edge = edges[e];
            if (edge.x <= y && y < edge.y) {
                let x = edge.z + (y - edge.x) * edge.w;
                left = min(left, x);
                right = max(right, x);
            }
        }
        let first_u = max(ceil(left - 0.5), 0.0);
        let last_u = min(floor(right - 0.5), f32(w - 1));
        if (first_u > last_u) {
            continue;
        }
        let row_inverse = per_y * y + constant;
        let row = image + u32(v * w);
        let x_first = first_u + 0.5;
        for (var offset = 0.0; offset <= last_u - first_u; offset += 1.0) {
            let z = 1.0 / (per_x * (x_first + offset) + row_inverse);
            if (!(z > near_m && z <= params.max_range_m)) {
                continue;
            }
            let steps = min(max(z * params.key_scale, 0.0), 16777215.0);
            let key = (u32(steps) << 8u) | patch_class;
            atomicMax(&zbuffer[row + u32(first_u + offset)], ~key);
        }
    }
}

@compute @workgroup_size(64)
fn draw_patches(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) lane: u32) {
    let r = group.y * params.patch_groups_x + group.x;
    if (r >= params.patch_run_count) {
        return;
    }
    let run = patch_runs[r];
    let pose = poses[run.particle];
    let image = run.particle * params.width * params.height;
    for (var k = run.start; k < run.end; k += 1u) {
        draw_patch(k, pose, image, lane);
    }
}

@group(0) @binding(5) var<storage, read> segmentation: array<u32>;
@group(0) @binding(6) var<storage, read> rendered: array<u32>;
@group(0) @binding(7) var<storage, read_write> counts: array<u32>;

// Per class: segmentation pixels, rendered pixels (on scored pixels), intersection.
var<workgroup> tally: array<atomic<u32>, 96>;

// The inverted key of pixel (u, v) of the image at `image` (0 where empty or outside).
fn key_at(image: u32, u: i32, v: i32) -> u32 {
    if (u < 0 || v < 0 || u >= i32(params.width) || v >= i32(params.height)) {
        return 0u;
    }
    return rendered[image + u32(v) * params.width + u32(u)];
}

// A pixel's inverted key `c` after one pass of `render::fill_holes`, given its eight
// neighbours' `n` (left, right, above, below, then the diagonals in opposite pairs): its own
// where drawn, or where it is empty but both neighbours of an opposite pair are drawn, its
// nearest neighbour's (the largest inverted key); 0 where empty.
fn closed(c: u32, n: array<u32, 8>) -> u32 {
    if (c != 0u) {
        return c;
    }
    let between = (n[0] != 0u && n[1] != 0u) || (n[2] != 0u && n[3] != 0u)
        || (n[4] != 0u && n[5] != 0u) || (n[6] != 0u && n[7] != 0u);
    if (!between) {
        return 0u;
    }
    var nearest = 0u;
    for (var k = 0; k < 8; k += 1) {
        nearest = max(nearest, n[k]);
    }
    return nearest;
}

const DU = array<i32, 8>(-1, 1, 0, 0, -1, 1, 1, -1);
const DV = array<i32, 8>(0, 0, -1, 1, -1, 1, -1, 1);

// Pixel (u, v) of the image at `image` after the first pass of the hole filling (0 where
// empty or outside).
fn filled_once(image: u32, u: i32, v: i32) -> u32 {
    if (u < 0 || v < 0 || u >= i32(params.width) || v >= i32(params.height)) {
        return 0u;
    }
    var n: array<u32, 8>;
    for (var k = 0; k < 8; k += 1) {
        n[k] = key_at(image, u + DU[k], v + DV[k]);
    }
    return closed(key_at(image, u, v), n);
}

// The inverted key of pixel `i` of the image at `image` after the hole filling's two passes
// (`render::fill_holes`), 0 where empty.
fn filled(image: u32, i: u32) -> u32 {
    let u = i32(i % params.width);
    let v = i32(i / params.width);
    let c = filled_once(image, u, v);
    if (c != 0u) {
        return c;
    }
    var n: array<u32, 8>;
    for (var k = 0; k < 8; k += 1) {
        n[k] = filled_once(image, u + DU[k], v + DV[k]);
    }
    return closed(0u, n);
}

@compute @workgroup_size(256)
fn reduce(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) lane: u32) {
    let particle = group.x;
    if (lane < 3u * CLASS_SLOTS) {
        atomicStore(&tally[lane], 0u);
    }
    workgroupBarrier();
    let n = params.width * params.height;
    let image = particle * n;
    for (var i = lane; i < n; i += 256u) {
        let s = segmentation[i];
        if (s == params.ignored) {
            continue;
        }
        atomicAdd(&tally[s], 1u);
        let stored = filled(image, i);
        if (stored == 0u) {
            continue;
        }
        let r = (~stored) & 0xFFu;
        if (r < CLASS_SLOTS && r != params.unlabeled) {
            atomicAdd(&tally[CLASS_SLOTS + r], 1u);
            if (r == s) {
                atomicAdd(&tally[2u * CLASS_SLOTS + s], 1u);
            }
        }
    }
    workgroupBarrier();
    if (lane < 3u * CLASS_SLOTS) {
        counts[particle * 3u * CLASS_SLOTS + lane] = atomicLoad(&tally[lane]);
    }
}
