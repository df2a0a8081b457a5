//! Scene sampling for the synthetic generator: objects standing on a textured table without
//! interpenetration, random camera poses looking at them (elevation, azimuth, roll, distance chosen
//! so the objects fill the view), random intrinsics and lighting; one rendering and one sensor
//! simulation per view.
//!
//! World frame: table top at `y = 0`, `+y` up. An object stands with its canonical `+y` up —
//! `world_from_object = (R_y(yaw), (x, s_y / 2, z))` — or, for boxes, bricks, cans, bottles and
//! brackets with probability `tipped_fraction`, lies on a side (`R_y(yaw) · R_tip`, a quarter or
//! half turn about x or z, resting on a face of its tight box). A view stores `camera_from_world` and, per
//! object, `camera_from_object = camera_from_world ∘ world_from_object` (CONVENTIONS §1, metres).

use glam::{DMat3, DVec3};

use super::noise::{sensor_depth, sensor_rgb};
use super::render::{Environment, Intrinsics, PlacedObject, RenderBuffers, render};
use super::shapes::{Category, Shape};
use super::{RngExt, SynthConfig, scene_rng};

/// One rendered camera view of a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct View {
    pub intrinsics: Intrinsics,
    /// `camera_from_world` (rotation, translation in m).
    pub camera_from_world: (DMat3, DVec3),
    /// Every object of the scene with its `camera_from_object` pose in this view.
    pub objects: Vec<PlacedObject>,
    /// Exact rendering (depth, instance ids, NOCS, silhouettes, noise-free colour).
    pub render: RenderBuffers,
    /// Sensor depth (m, 0 = no reading), row-major.
    pub depth: Vec<f32>,
    /// Sensor colour, row-major.
    pub rgb: Vec<[u8; 3]>,
}

/// One generated scene: its objects and views.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneData {
    /// Scene index (the BOP scene id).
    pub index: usize,
    /// BOP object id of each object (`100 · index + k + 1`, unique in the dataset).
    pub obj_ids: Vec<u32>,
    pub shapes: Vec<Shape>,
    /// `world_from_object` of each object.
    pub world_from_object: Vec<(DMat3, DVec3)>,
    pub views: Vec<View>,
}

/// Generates scene `index` of the dataset seeded with `seed` (deterministic; `cfg` must be valid).
pub fn generate_scene(cfg: &SynthConfig, seed: u64, index: usize) -> SceneData {
    let mut rng = scene_rng(seed, index);
    let cats = cfg.category_list();
    let n = cfg.objects_min + rng.below(cfg.objects_max - cfg.objects_min + 1);
    let mut shapes: Vec<Shape> = (0..n)
        .map(|_| {
            let c = cats[rng.below(cats.len())];
            Shape::random(c, &mut rng)
        })
        .collect();
    // Some objects lie on a side: a quarter or half turn about x or z before the yaw.
    let tips: Vec<DMat3> = shapes
        .iter()
        .map(|s| {
            use std::f64::consts::{FRAC_PI_2, PI};
            if can_tip(s.category) && rng.chance(cfg.tipped_fraction) {
                match rng.below(5) {
                    0 => DMat3::from_rotation_x(FRAC_PI_2),
                    1 => DMat3::from_rotation_x(-FRAC_PI_2),
                    2 => DMat3::from_rotation_z(FRAC_PI_2),
                    3 => DMat3::from_rotation_z(-FRAC_PI_2),
                    _ => DMat3::from_rotation_x(PI),
                }
            } else {
                DMat3::IDENTITY
            }
        })
        .collect();
    // World-axis extents of each (tipped) object: the tip maps axes to axes, so the box stays tight.
    let ext: Vec<DVec3> = shapes
        .iter()
        .zip(&tips)
        .map(|(s, r)| {
            let m = DMat3::from_cols(r.x_axis.abs(), r.y_axis.abs(), r.z_axis.abs());
            m * s.size_m()
        })
        .collect();
    // Place objects: non-overlapping footprint circles in a disc that grows when crowded.
    let foot: Vec<f64> = ext.iter().map(|e| 0.5 * e.x.hypot(e.z)).collect();
    let mut region = 0.02 + 0.6 * foot.iter().map(|r| r * r).sum::<f64>().sqrt();
    let mut placed: Vec<(f64, f64, f64)> = Vec::new(); // x, z, footprint radius
    let mut keep = Vec::new();
    for (k, &r) in foot.iter().enumerate() {
        let mut ok = None;
        for attempt in 0..400 {
            if attempt % 50 == 49 {
                region *= 1.15;
            }
            let rad = region * rng.unit().sqrt();
            let ang = rng.uniform(0.0, std::f64::consts::TAU);
            let (x, z) = (rad * ang.cos(), rad * ang.sin());
            if placed
                .iter()
                .all(|&(px, pz, pr)| (px - x).hypot(pz - z) > pr + r + 0.005)
            {
                ok = Some((x, z));
                break;
            }
        }
        if let Some((x, z)) = ok {
            placed.push((x, z, r));
            keep.push(k);
        }
    }
    shapes = keep.iter().map(|&k| shapes[k].clone()).collect();
    let ext: Vec<DVec3> = keep.iter().map(|&k| ext[k]).collect();
    let world_from_object: Vec<(DMat3, DVec3)> = keep
        .iter()
        .zip(&placed)
        .zip(&ext)
        .map(|((&k, &(x, z, _)), e)| {
            let yaw = rng.uniform(0.0, std::f64::consts::TAU);
            (
                DMat3::from_rotation_y(yaw) * tips[k],
                DVec3::new(x, e.y * 0.5, z),
            )
        })
        .collect();
    let obj_ids: Vec<u32> = (0..shapes.len())
        .map(|k| (100 * index + k + 1) as u32)
        .collect();

    // Table and floor (shared by all views).
    let cx = placed.iter().map(|p| p.0).sum::<f64>() / placed.len().max(1) as f64;
    let cz = placed.iter().map(|p| p.1).sum::<f64>() / placed.len().max(1) as f64;
    let reach = placed
        .iter()
        .map(|&(x, z, r)| (x - cx).hypot(z - cz) + r)
        .fold(0.05, f64::max);
    let table_half = (
        (reach + rng.uniform(0.2, 0.6)).max(0.4) + cx.abs(),
        (reach + rng.uniform(0.2, 0.6)).max(0.3) + cz.abs(),
    );
    let floor_y = -rng.uniform(0.7, 0.8);
    let table_kind = rng.below(3) as u32;
    let wood = DVec3::new(
        rng.uniform(0.45, 0.7),
        rng.uniform(0.3, 0.45),
        rng.uniform(0.15, 0.3),
    );
    let (table_a, table_b) = match table_kind {
        0 => (wood, wood * rng.uniform(0.55, 0.8)),
        1 => {
            let g = DVec3::splat(rng.uniform(0.5, 0.9));
            (
                g,
                g * DVec3::new(
                    rng.uniform(0.7, 1.0),
                    rng.uniform(0.7, 1.0),
                    rng.uniform(0.7, 1.0),
                ),
            )
        }
        _ => {
            let g = DVec3::new(
                rng.uniform(0.2, 0.8),
                rng.uniform(0.2, 0.8),
                rng.uniform(0.2, 0.8),
            );
            (g, g * 0.7)
        }
    };
    let floor_color = DVec3::splat(rng.uniform(0.2, 0.5));
    let background = DVec3::splat(rng.uniform(0.5, 0.9));
    let env_seed = (rng.unit() * u32::MAX as f64) as u32;
    let height = ext.iter().map(|e| e.y).fold(0.0, f64::max);
    let radius = placed
        .iter()
        .zip(&ext)
        .map(|(&(x, z, _), e)| (x - cx).hypot(z - cz) + 0.5 * e.length())
        .fold(0.05, f64::max);

    let mut views = Vec::with_capacity(cfg.views_per_scene);
    for _ in 0..cfg.views_per_scene {
        let (w, h) = (cfg.width as f64, cfg.height as f64);
        let fx = w * rng.uniform(cfg.focal_over_width[0], cfg.focal_over_width[1]);
        let fy = fx * (1.0 + cfg.aspect_jitter * (2.0 * rng.unit() - 1.0));
        let k = Intrinsics {
            fx,
            fy,
            cx: (w - 1.0) * 0.5 + cfg.principal_jitter_px * (2.0 * rng.unit() - 1.0),
            cy: (h - 1.0) * 0.5 + cfg.principal_jitter_px * (2.0 * rng.unit() - 1.0),
            width: cfg.width,
            height: cfg.height,
        };
        let half_fov = (w * 0.5 / fx).atan().min((h * 0.5 / fy).atan());
        let target = DVec3::new(
            cx + 0.15 * radius * rng.normal(),
            height * rng.uniform(0.1, 0.4),
            cz + 0.15 * radius * rng.normal(),
        );
        let dist = (radius / half_fov.sin() * rng.uniform(0.75, 1.25))
            .clamp(cfg.distance_m[0], cfg.distance_m[1]);
        let elev = rng
            .uniform(cfg.elevation_deg[0], cfg.elevation_deg[1])
            .to_radians();
        let azim = rng.uniform(0.0, std::f64::consts::TAU);
        let eye = target
            + dist * DVec3::new(elev.cos() * azim.sin(), elev.sin(), elev.cos() * azim.cos());
        let fwd = (target - eye).normalize();
        let down = (DVec3::NEG_Y - fwd * DVec3::NEG_Y.dot(fwd)).normalize();
        let right = down.cross(fwd);
        let roll = (cfg.roll_deg * (2.0 * rng.unit() - 1.0)).to_radians();
        let (sr, cr) = roll.sin_cos();
        let (right, down) = (right * cr + down * sr, down * cr - right * sr);
        let world_from_camera = DMat3::from_cols(right, down, fwd);
        let rot_cw = world_from_camera.transpose();
        let t_cw = -(rot_cw * eye);
        let objects: Vec<PlacedObject> = shapes
            .iter()
            .zip(&world_from_object)
            .map(|(s, (r, t))| PlacedObject {
                shape: s.clone(),
                rotation: rot_cw * *r,
                translation: rot_cw * *t + t_cw,
            })
            .collect();
        let l_elev = rng.uniform(35.0f64, 85.0).to_radians();
        let l_azim = rng.uniform(0.0, std::f64::consts::TAU);
        let light_w = DVec3::new(
            l_elev.cos() * l_azim.sin(),
            l_elev.sin(),
            l_elev.cos() * l_azim.cos(),
        );
        let intensity = rng.uniform(0.6, 0.95);
        let env = Environment {
            rotation: rot_cw,
            translation: t_cw,
            table_half,
            floor_y,
            table_a,
            table_b,
            table_kind,
            floor_color,
            background,
            light_dir: rot_cw * light_w,
            light_color: DVec3::new(
                intensity * rng.uniform(0.93, 1.07),
                intensity,
                intensity * rng.uniform(0.93, 1.07),
            ),
            ambient: rng.uniform(0.15, 0.35),
            seed: env_seed,
        };
        let baseline = if cfg.noise.enabled {
            cfg.noise.projector_baseline_m
        } else {
            0.0
        };
        let render = render(k, &env, &objects, baseline);
        let depth = sensor_depth(&render, &cfg.noise, &mut rng);
        let rgb = sensor_rgb(&render, &cfg.noise, &mut rng);
        views.push(View {
            intrinsics: k,
            camera_from_world: (rot_cw, t_cw),
            objects,
            render,
            depth,
            rgb,
        });
    }
    SceneData {
        index,
        obj_ids,
        shapes,
        world_from_object,
        views,
    }
}

/// Categories that may lie on a side (they rest stably on a face of their tight box).
fn can_tip(c: Category) -> bool {
    matches!(
        c,
        Category::Box | Category::Brick | Category::Can | Category::Bottle | Category::LBracket
    )
}
