//! A ball hung on a string (`[object.tether]`): a pendulum of the string's length, whose
//! swing keeps its energy (the string's damping acts on its stretching only), slack
//! strings do not push, and a cut string lets the ball fall.

use sim::{Scene, Simulator};

fn hung(length: f64, offset: f64) -> Simulator {
    let anchor = [0.0, 0.0, 2.0];
    // The ball starts `offset` to the side, on the circle of the string's length.
    let z = anchor[2] - (length * length - offset * offset).sqrt();
    let scene = Scene::from_toml_str(&format!(
        "[simulation]\nsubsteps = 4\n[[object]]\nname = \"ball\"\nshape = {{ type = \"sphere\", radius = 0.015 }}\nmass = 0.03\nposition = [{offset}, 0.0, {z}]\ntether = {{ anchor = [0.0, 0.0, 2.0] }}\n"
    ))
    .unwrap();
    Simulator::new(&scene, 0).unwrap()
}

#[test]
fn a_hung_ball_swings_with_the_pendulum_period_and_keeps_its_energy() {
    let (length, offset) = (1.0, 0.03);
    let mut s = hung(length, offset);
    let g = s.gravity;
    // Kinetic + gravity + the string's elastic energy.
    let energy = |s: &Simulator| {
        let o = &s.objects[0];
        let t = o.tether.unwrap();
        let stretch = ((o.position - t.anchor).norm() - t.length).max(0.0);
        o.energy(&s.gravity) + 0.5 * t.stiffness * stretch * stretch
    };
    // The string's stretch under the weight settles first (its damping takes the radial
    // transient of starting unstretched); the swing's energy is measured from then.
    for _ in 0..(0.5 / s.dt) as usize {
        s.step();
    }
    let e0 = energy(&s);
    // Time the zero crossings of x over 10 s.
    let mut crossings = Vec::new();
    let mut prev = s.objects[0].position.x;
    let mut e_max_dev: f64 = 0.0;
    let mut stretch_max: f64 = 0.0;
    let steps = (10.0 / s.dt) as usize;
    for k in 0..steps {
        s.step();
        let x = s.objects[0].position.x;
        if prev > 0.0 && x <= 0.0 || prev < 0.0 && x >= 0.0 {
            crossings.push((k + 1) as f64 * s.dt);
        }
        prev = x;
        e_max_dev = e_max_dev.max((energy(&s) - e0).abs());
        let o = &s.objects[0];
        stretch_max =
            stretch_max.max((o.position - nalgebra::Vector3::new(0.0, 0.0, 2.0)).norm() - length);
    }
    let half_periods: Vec<f64> = crossings.windows(2).map(|w| w[1] - w[0]).collect();
    let period = 2.0 * half_periods.iter().sum::<f64>() / half_periods.len() as f64;
    let expected = 2.0 * std::f64::consts::PI * (length / g.norm()).sqrt();
    eprintln!(
        "period {period:.4} s (small-angle {expected:.4} s), energy drift {e_max_dev:.2e} J of \
         {:.2e} J swing, stretch {:.2} mm",
        0.03 * g.norm() * (length - (length * length - offset * offset).sqrt()),
        stretch_max * 1e3
    );
    assert!(
        (period - expected).abs() < 0.01 * expected,
        "period {period} against {expected}"
    );
    // The swing's energy (4.4e-4 J) kept within 2 %.
    let swing = 0.03 * g.norm() * (length - (length * length - offset * offset).sqrt());
    assert!(e_max_dev < 0.02 * swing, "energy drift {e_max_dev} J");
    assert!(stretch_max < 5e-4, "the string stretched {stretch_max} m");
}

#[test]
fn a_cut_string_lets_the_ball_fall_and_a_slack_one_does_not_push() {
    let mut s = hung(1.0, 0.0);
    for _ in 0..500 {
        s.step();
    }
    let z_hung = s.objects[0].position.z;
    assert!((z_hung - 1.0).abs() < 1e-3, "hangs at {z_hung}");
    // Thrown up: the slack string does not pull it back down faster than gravity.
    s.objects[0].velocity.z = 1.0;
    let v0 = s.objects[0].velocity.z;
    s.step();
    let dv = s.objects[0].velocity.z - v0;
    assert!((dv + s.gravity.norm() * s.dt).abs() < 1e-9, "dv {dv}");
    // Cut: free fall.
    s.objects[0].tether = None;
    s.objects[0].velocity.z = 0.0;
    let z0 = s.objects[0].position.z;
    for _ in 0..100 {
        s.step();
    }
    let fall = z0 - s.objects[0].position.z;
    assert!(
        (fall - 0.5 * s.gravity.norm() * 0.1 * 0.1).abs() < 2e-3,
        "fell {fall} m"
    );
}

#[test]
fn a_bad_tether_is_refused_by_name() {
    let err = Scene::from_toml_str(
        "[[object]]\nshape = { type = \"sphere\", radius = 0.015 }\nmass = 0.03\nposition = [0, 0, 1]\ntether = { anchor = [0, 0, 2], length = -1.0 }\n",
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("object[0].tether.length"), "{err}");
}
