//! Contacts with a free ball create no energy (issue 12): a ball in a V-groove of two
//! static boxes, dropped with a spin, loses energy at every step in the aggregate (its
//! kinetic plus potential energy never exceeds the initial one: the contacts' elastic
//! energy is non-negative) and comes to rest; without a spin it stays still.
//!
//! The stick spring of a ball's contact measured the geometric contact point, which does
//! not move when the ball spins in place, while its damper saw the spin: the pair was
//! not conservative and a ball pinched in the gripper spun at ~300 rad/s from nothing.

use sim::{Scene, Simulator};

/// The groove runs along x at height `z0`; its faces are inclined by 45 degrees.
fn groove(spin: f64, mass: f64, radius: f64) -> Simulator {
    let z0 = 0.5;
    let a = std::f64::consts::FRAC_PI_4;
    let (sa, ca) = a.sin_cos();
    // Box of roll +a on the +y side: top normal (0, -sin a, cos a), in-plane (0, cos a, sin a).
    let c1 = [0.0, 0.2 * ca + 0.05 * sa, z0 + 0.2 * sa - 0.05 * ca];
    let c2 = [0.0, -c1[1], c1[2]];
    let zc = z0 + radius * 2f64.sqrt() + 0.0005;
    let toml = format!(
        "[[box]]\nsize = [1.0, 0.4, 0.1]\nposition = [{}, {}, {}]\nrpy = [{a}, 0.0, 0.0]\nfriction = 1.0\n\
         [[box]]\nsize = [1.0, 0.4, 0.1]\nposition = [{}, {}, {}]\nrpy = [{}, 0.0, 0.0]\nfriction = 1.0\n\
         [[object]]\nshape = {{ type = \"sphere\", radius = {radius} }}\nmass = {mass}\nfriction = 1.0\n\
         restitution = 0.2\nposition = [0.0, 0.0, {zc}]\nangular_velocity = [{spin}, 0.0, 0.0]\n",
        c1[0], c1[1], c1[2], c2[0], c2[1], c2[2], -a
    );
    let scene = Scene::from_toml_str(&toml).expect("scene");
    Simulator::new(&scene, 0).expect("simulator")
}

/// Runs `seconds`; returns (largest energy excess over the initial energy (J), final
/// spin (rad/s), final speed (m/s), largest spin (rad/s)).
fn run(spin: f64, mass: f64, radius: f64, seconds: f64) -> (f64, f64, f64, f64) {
    let mut s = groove(spin, mass, radius);
    let g = s.gravity;
    let e0 = s.objects[0].energy(&g);
    let (mut excess, mut max_spin) = (f64::NEG_INFINITY, 0.0f64);
    for _ in 0..(seconds / s.dt).round() as usize {
        s.step();
        let o = &s.objects[0];
        excess = excess.max(o.energy(&g) - e0);
        max_spin = max_spin.max(o.angular_velocity.norm());
    }
    let o = &s.objects[0];
    (
        excess,
        o.angular_velocity.norm(),
        o.velocity.norm(),
        max_spin,
    )
}

#[test]
fn a_spinning_ball_in_a_groove_loses_its_energy_and_comes_to_rest() {
    for (mass, radius) in [(0.03, 0.015), (0.5, 0.05)] {
        let (excess, spin, speed, max_spin) = run(40.0, mass, radius, 2.0);
        println!(
            "m {mass} kg r {radius} m, spin 40 rad/s: energy excess {excess:.3e} J, final \
             spin {spin:.2e} rad/s, speed {speed:.2e} m/s, largest spin {max_spin:.1} rad/s"
        );
        assert!(excess <= 1e-9, "energy created: {excess} J");
        assert!(max_spin <= 40.0 + 1e-9, "spun up to {max_spin} rad/s");
        assert!(spin < 0.5, "still spinning at {spin} rad/s");
        assert!(speed < 0.01, "still moving at {speed} m/s");
    }
}

#[test]
fn a_ball_at_rest_in_a_groove_does_not_start_spinning() {
    let (excess, spin, speed, max_spin) = run(0.0, 0.03, 0.015, 2.0);
    println!(
        "at rest: energy excess {excess:.3e} J, final spin {spin:.2e} rad/s, speed \
         {speed:.2e} m/s, largest spin {max_spin:.2e} rad/s"
    );
    assert!(excess <= 1e-9, "energy created: {excess} J");
    assert!(max_spin < 0.5, "spun up to {max_spin} rad/s");
    assert!(speed < 0.01, "moving at {speed} m/s");
}
