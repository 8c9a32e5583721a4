use uop_labeler::*;
fn prism(n: usize, r: f64, h: f64) -> Mesh {
    let mut v = Vec::new();
    for i in 0..n {
        let a = std::f64::consts::TAU * i as f64 / n as f64;
        v.push([r * a.cos(), r * a.sin(), -h / 2.0]);
    }
    for i in 0..n {
        let a = std::f64::consts::TAU * i as f64 / n as f64;
        v.push([r * a.cos(), r * a.sin(), h / 2.0]);
    }
    v.push([0.0, 0.0, -h / 2.0]);
    v.push([0.0, 0.0, h / 2.0]);
    let (cb, ct) = (2 * n as u32, 2 * n as u32 + 1);
    let mut t = Vec::new();
    for i in 0..n as u32 {
        let j = (i + 1) % n as u32;
        let nn = n as u32;
        t.push([i, j, j + nn]);
        t.push([i, j + nn, i + nn]);
        t.push([cb, j, i]);
        t.push([ct, i + nn, j + nn]);
    }
    Mesh::new(v, t)
}
fn boxm(x: f64, y: f64, z: f64) -> Mesh {
    let mut v = Vec::new();
    for &zz in &[-z / 2.0, z / 2.0] {
        for &yy in &[-y / 2.0, y / 2.0] {
            for &xx in &[-x / 2.0, x / 2.0] {
                v.push([xx, yy, zz]);
            }
        }
    }
    let t = vec![
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    Mesh::new(v, t)
}
fn main() {
    if std::env::var("DBG").is_ok() {
        dbg_main();
        return;
    }
    if std::env::var("DBG2").is_ok() {
        dbg2();
        return;
    }
    let which = std::env::args().nth(1).unwrap_or("box".into());
    let m = match which.as_str() {
        "box" => boxm(0.1, 0.2, 0.3),
        "cyl32" => prism(32, 0.05, 0.1),
        "cyl16" => prism(16, 0.05, 0.2),
        "p24" => prism(24, 0.05, 0.05),
        _ => panic!(),
    };
    let p = Params::default();
    let mut st = StageTimes::default();
    let t = std::time::Instant::now();
    let a = label_mesh(&which, "x", &m, &p, &mut st).unwrap();
    eprintln!("{:?} total {:?}", st, t.elapsed());
    println!("drops {:?}", a.drops);
    for pl in &a.planes {
        println!(
            "n={:.3?} drops={} stable={} margin={:.2} sup={} trials={:?}",
            pl.normal,
            pl.drops,
            pl.stable,
            pl.tilt_margin_deg,
            pl.support_points,
            pl.tilt_trials
                .iter()
                .map(|t| (
                    t.rotation_deg as f32,
                    (t.slide_m * 1000.0) as f32,
                    t.instability.unwrap_or(-1.0) as f32
                ))
                .collect::<Vec<_>>()
        );
    }
}
#[allow(dead_code)]
pub fn dbg_main() {
    use glam::*;
    let m = boxm(0.1, 0.2, 0.3);
    let pts: Vec<DVec3> = m.vertices.iter().map(|v| DVec3::from_array(*v)).collect();
    let h = hull::ConvexHull::new(&pts).unwrap();
    println!("hull v={} f={}", h.vertices.len(), h.facets.len());
    println!("poly {:?}", h.support_polygon(-DVec3::Z, 1e-5));
    println!("margin {:?}", h.tilt_margin(-DVec3::Z, DVec3::ZERO));
    let model = physics::RigidModel {
        hull: h.vertices.clone(),
        mass: 1.0,
        inertia: DMat3::from_diagonal(DVec3::splat(0.01)),
        size: 0.3,
    };
    let s = physics::SimSettings {
        dt: 1.0 / 240.0,
        gravity: DVec3::new(0.0, 0.0, -9.81),
        friction: 0.5,
        solver_iterations: 4,
        window: 48,
        stop_at_rest: false,
        eps_rest: 1e-5,
        max_steps: 100,
        gap: 0.01,
        abort_beyond: None,
        full_support_contacts: true,
    };
    let r = physics::run_trials(&model, &[DQuat::from_rotation_x(0.785)], &s);
    println!("{:?}", r);
}
#[allow(dead_code)]
pub fn dbg2() {
    use glam::*;
    let m = boxm(0.0667, 0.1333, 0.2);
    let pts: Vec<DVec3> = m.vertices.iter().map(|v| DVec3::from_array(*v)).collect();
    let h = hull::ConvexHull::new(&pts).unwrap();
    let model = physics::RigidModel {
        hull: h.vertices.clone(),
        mass: 0.89,
        inertia: DMat3::from_diagonal(DVec3::new(0.0043, 0.0033, 0.0016)),
        size: 0.2,
    };
    let s = physics::SimSettings {
        dt: 1.0 / 240.0,
        gravity: DVec3::new(0.0, 0.0, -9.81),
        friction: 0.5,
        solver_iterations: 4,
        window: 48,
        stop_at_rest: true,
        eps_rest: 2e-5,
        max_steps: 2400,
        gap: 0.002,
        abort_beyond: None,
        full_support_contacts: true,
    };
    let g = physics::orientations::dedupe_by_down(&physics::orientations::euler_grid());
    let starts: Vec<DQuat> = g.iter().map(|x| x.0).collect();
    for r in physics::run_trials(&model, &starts, &s) {
        println!(
            "settled {} steps {} U {:?} rot {:.1} disp {:.4?}",
            r.settled,
            r.steps,
            r.instability,
            r.rotation_deg(),
            r.displacement
        );
    }
}
