//! Free rigid objects against closed forms and the friction/restitution laws.

use sim::{Scene, Simulator};

fn sim_of(toml: &str) -> Simulator {
    let scene = Scene::from_toml_str(toml).expect("scene");
    Simulator::new(&scene, 0).expect("simulator")
}

#[test]
fn free_fall_matches_the_closed_form() {
    let mut s = sim_of(
        "[[object]]\nshape = { type = \"sphere\", radius = 0.1 }\nmass = 2.0\nposition = [0.0, 0.0, 100.0]\nvelocity = [1.0, 0.0, 0.0]\n",
    );
    let (g, h) = (9.81, s.dt);
    let n = 2000;
    for _ in 0..n {
        s.step();
    }
    let t = n as f64 * h;
    let o = &s.objects[0];
    // Velocity is exact for a constant force; the position of symplectic Euler differs
    // from z0 - g t^2 / 2 by exactly g h t / 2.
    assert!((o.velocity.z + g * t).abs() < 1e-9, "vz {}", o.velocity.z);
    let closed = 100.0 - 0.5 * g * t * t;
    let err = o.position.z - closed;
    assert!((err + 0.5 * g * h * t).abs() < 1e-9, "z error {err}");
    assert!((o.position.x - t).abs() < 1e-9);
}

#[test]
fn box_resting_on_the_floor_creeps_less_than_1mm_in_10s() {
    let mut s = sim_of(
        "[[object]]\nshape = { type = \"box\", size = [0.3, 0.2, 0.1] }\nmass = 3.0\nposition = [0.0, 0.0, 0.05]\n",
    );
    let p0 = s.objects[0].position;
    for _ in 0..10_000 {
        s.step();
    }
    let d = s.objects[0].position - p0;
    let horiz = (d.x * d.x + d.y * d.y).sqrt();
    assert!(horiz < 1e-3, "creep {horiz} m");
    assert!(d.z.abs() < 1e-3, "sinks {}", d.z);
}

/// A box on an incline of slope `tan_theta`, friction 0.5 on both surfaces: returns the
/// distance slid along the incline after `seconds`.
fn incline_slide(tan_theta: f64, seconds: f64) -> f64 {
    let th = tan_theta.atan();
    // The incline: a large static box pitched by -th about y (top face rises towards -x).
    let (s_, c_) = th.sin_cos();
    // Free box: same orientation, resting on the top face (centre 0.5 + 0.05 along the
    // incline's normal from the incline's centre). Rotation about y by angle a: normal
    // R z = (sin a, 0, cos a).
    let a = -th;
    let nrm = [a.sin(), 0.0, a.cos()];
    let d = 0.5 + 0.05;
    let qw = (a / 2.0).cos();
    let qy = (a / 2.0).sin();
    let toml = format!(
        "[[box]]\nsize = [20.0, 4.0, 1.0]\nposition = [0.0, 0.0, 0.0]\nrpy = [0.0, {a}, 0.0]\nfriction = 0.5\n\
         [[object]]\nshape = {{ type = \"box\", size = [0.2, 0.2, 0.1] }}\nmass = 2.0\nfriction = 0.5\n\
         position = [{}, 0.0, {}]\norientation = [{qw}, 0.0, {qy}, 0.0]\n",
        nrm[0] * d,
        nrm[2] * d
    );
    let _ = (s_, c_);
    let mut s = sim_of(&toml);
    let p0 = s.objects[0].position;
    let n = (seconds / s.dt) as usize;
    for _ in 0..n {
        s.step();
    }
    (s.objects[0].position - p0).norm()
}

#[test]
fn box_on_an_incline_below_the_friction_angle_sticks() {
    // tan(theta) = 0.4 < mu = 0.5: static friction holds it (no creep).
    let d = incline_slide(0.4, 10.0);
    assert!(d < 1e-3, "slid {d} m with tan(theta) < mu");
}

#[test]
fn box_on_an_incline_above_the_friction_angle_slides() {
    // tan(theta) = 0.6 > mu = 0.5: a = g (sin - mu cos) = 0.77 m/s^2 -> 0.385 m in 1 s.
    let d = incline_slide(0.6, 1.0);
    let th = 0.6f64.atan();
    let expected = 0.5 * 9.81 * (th.sin() - 0.5 * th.cos()) * 1.0;
    assert!(d > 0.05, "did not slide ({d} m) with tan(theta) > mu");
    assert!(
        (d - expected).abs() < 0.1 * expected,
        "slid {d} m, Coulomb says {expected}"
    );
}

fn bounce_ratio(e: f64) -> f64 {
    let toml = format!(
        "[simulation]\ndt = 0.0001\n[ground]\nrestitution = {e}\n\
         [[object]]\nshape = {{ type = \"sphere\", radius = 0.1 }}\nmass = 0.5\nrestitution = {e}\nposition = [0.0, 0.0, 1.1]\n"
    );
    let mut s = sim_of(&toml);
    let h0 = 1.0;
    // Fall, bounce, then record the apex of the first rebound.
    let mut bounced = false;
    let mut apex: f64 = 0.0;
    for _ in 0..30_000 {
        s.step();
        let o = &s.objects[0];
        if !bounced && o.velocity.z > 0.0 {
            bounced = true;
        }
        if bounced {
            apex = apex.max(o.position.z - 0.1);
            if o.velocity.z < 0.0 && o.position.z > 0.15 {
                break;
            }
        }
    }
    apex / h0
}

#[test]
fn dropped_ball_bounces_to_e_squared_of_its_height() {
    for e in [0.5, 0.8] {
        let r = bounce_ratio(e);
        assert!(
            (r - e * e).abs() < 0.05 * e * e + 0.01,
            "e = {e}: ratio {r}, e^2 = {}",
            e * e
        );
    }
}
