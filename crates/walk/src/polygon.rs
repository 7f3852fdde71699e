//! Sole rectangles, support polygons (convex hull in double support) and their margins.
//! All in the ground plane (x, y), m.

use nalgebra::Vector2;

/// A sole rectangle: centre, yaw and full side lengths.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SoleRect {
    /// Centre of the sole (m).
    pub centre: Vector2<f64>,
    /// Yaw of the sole (rad).
    pub yaw: f64,
    /// Length along the sole's x (m).
    pub length: f64,
    /// Width along the sole's y (m).
    pub width: f64,
}

impl SoleRect {
    /// The four corners, counter-clockwise.
    pub fn corners(&self) -> [Vector2<f64>; 4] {
        let (s, c) = self.yaw.sin_cos();
        let ex = Vector2::new(c, s) * (0.5 * self.length);
        let ey = Vector2::new(-s, c) * (0.5 * self.width);
        [
            self.centre - ex - ey,
            self.centre + ex - ey,
            self.centre + ex + ey,
            self.centre - ex + ey,
        ]
    }

    /// Whether two rectangles overlap (separating-axis test; touching counts as overlap
    /// only when the interiors intersect by more than `1e-12` m).
    pub fn overlaps(&self, other: &SoleRect) -> bool {
        let ca = self.corners();
        let cb = other.corners();
        for r in [self, other] {
            let (s, c) = r.yaw.sin_cos();
            for axis in [Vector2::new(c, s), Vector2::new(-s, c)] {
                let (mut amin, mut amax) = (f64::INFINITY, f64::NEG_INFINITY);
                let (mut bmin, mut bmax) = (f64::INFINITY, f64::NEG_INFINITY);
                for p in &ca {
                    let d = p.dot(&axis);
                    amin = amin.min(d);
                    amax = amax.max(d);
                }
                for p in &cb {
                    let d = p.dot(&axis);
                    bmin = bmin.min(d);
                    bmax = bmax.max(d);
                }
                if amax <= bmin + 1e-12 || bmax <= amin + 1e-12 {
                    return false;
                }
            }
        }
        true
    }
}

/// A convex polygon of at most 8 vertices (counter-clockwise), stored inline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConvexPolygon {
    /// Vertices; only the first `n` are used.
    pub v: [Vector2<f64>; 8],
    /// Number of vertices.
    pub n: usize,
}

impl ConvexPolygon {
    /// The polygon of one sole.
    pub fn from_rect(r: &SoleRect) -> Self {
        let c = r.corners();
        let mut v = [Vector2::zeros(); 8];
        v[..4].copy_from_slice(&c);
        Self { v, n: 4 }
    }

    /// The convex hull of two soles (Andrew's monotone chain on the 8 corners).
    pub fn hull_of(a: &SoleRect, b: &SoleRect) -> Self {
        let mut pts = [Vector2::zeros(); 8];
        pts[..4].copy_from_slice(&a.corners());
        pts[4..].copy_from_slice(&b.corners());
        pts.sort_by(|p, q| p.x.total_cmp(&q.x).then(p.y.total_cmp(&q.y)));
        let cross = |o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>| {
            (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
        };
        let mut hull = [Vector2::zeros(); 17];
        let mut k = 0usize;
        for p in pts.iter() {
            while k >= 2 && cross(&hull[k - 2], &hull[k - 1], p) <= 1e-15 {
                k -= 1;
            }
            hull[k] = *p;
            k += 1;
        }
        let lower = k + 1;
        for p in pts.iter().rev().skip(1) {
            while k >= lower && cross(&hull[k - 2], &hull[k - 1], p) <= 1e-15 {
                k -= 1;
            }
            hull[k] = *p;
            k += 1;
        }
        let n = (k - 1).min(8);
        let mut v = [Vector2::zeros(); 8];
        v[..n].copy_from_slice(&hull[..n]);
        Self { v, n }
    }

    /// Signed distance from `p` to the boundary: positive inside (the margin), negative
    /// outside (minus the distance to the polygon).
    pub fn margin(&self, p: &Vector2<f64>) -> f64 {
        let mut inside_min = f64::INFINITY;
        let mut outside = false;
        let mut dist_out = f64::INFINITY;
        for i in 0..self.n {
            let a = self.v[i];
            let b = self.v[(i + 1) % self.n];
            let e = b - a;
            let len = e.norm();
            // left normal points inside for a counter-clockwise polygon
            let d = (e.x * (p.y - a.y) - e.y * (p.x - a.x)) / len;
            if d < 0.0 {
                outside = true;
            }
            inside_min = inside_min.min(d);
            let t = ((p - a).dot(&e) / (len * len)).clamp(0.0, 1.0);
            dist_out = dist_out.min((a + e * t - p).norm());
        }
        if outside { -dist_out } else { inside_min }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn rect(x: f64, y: f64, yaw: f64) -> SoleRect {
        SoleRect {
            centre: Vector2::new(x, y),
            yaw,
            length: 0.2172,
            width: 0.138,
        }
    }

    #[test]
    fn margins_of_one_sole() {
        let p = ConvexPolygon::from_rect(&rect(0.0, 0.0, 0.0));
        assert!((p.margin(&Vector2::zeros()) - 0.069).abs() < 1e-12);
        assert!((p.margin(&Vector2::new(0.1, 0.0)) - 0.0086).abs() < 1e-12);
        assert!((p.margin(&Vector2::new(0.0, 0.1)) + 0.031).abs() < 1e-12);
    }

    #[test]
    fn hull_of_two_feet() {
        let h = ConvexPolygon::hull_of(&rect(0.0, 0.095, 0.0), &rect(0.0, -0.095, 0.0));
        assert_eq!(h.n, 4);
        assert!((h.margin(&Vector2::zeros()) - 0.1086).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn hull_contains_both_soles_and_is_convex(
            x in -0.3f64..0.3, y in -0.3f64..0.3, a in -1.0f64..1.0, b in -1.0f64..1.0
        ) {
            let r1 = rect(0.0, 0.0, a);
            let r2 = rect(x, y, b);
            let h = ConvexPolygon::hull_of(&r1, &r2);
            for c in r1.corners().iter().chain(r2.corners().iter()) {
                prop_assert!(h.margin(c) >= -1e-9);
            }
            prop_assert!(h.margin(&r1.centre) > 0.0);
            // overlap test agrees with sampled containment of the other centre
            if (r2.centre - r1.centre).norm() < 0.138 * 0.5 {
                prop_assert!(r1.overlaps(&r2));
            }
            if (r2.centre - r1.centre).norm() > 0.26 {
                prop_assert!(!r1.overlaps(&r2));
            }
        }
    }
}
