//! Polygon geometry for the checks of a scenario: area, simplicity, containment,
//! overlap and the inertia of an outline as a uniform plate.
//!
//! Outlines have at most [`super::limits::MAX_VERTICES`] vertices, so the pairwise edge
//! tests here (quadratic in one outline) cost a bounded amount per outline.

use glam::DVec2;

use crate::geom::{cross, perp, Pose};

/// Twice the signed area (positive counter-clockwise).
fn twice_area(vs: &[DVec2]) -> f64 {
    let n = vs.len();
    (0..n).map(|i| cross(vs[i], vs[(i + 1) % n])).sum()
}

/// The area enclosed (m^2), whatever the orientation.
pub fn area(vs: &[DVec2]) -> f64 {
    0.5 * twice_area(vs).abs()
}

/// Centroid of the enclosed region (the vertex mean if the area is zero).
pub fn centroid(vs: &[DVec2]) -> DVec2 {
    let n = vs.len();
    let a2 = twice_area(vs);
    if n == 0 {
        return DVec2::ZERO;
    }
    if a2.abs() < 1e-300 {
        return vs.iter().copied().sum::<DVec2>() / n as f64;
    }
    let mut c = DVec2::ZERO;
    for i in 0..n {
        let (p, q) = (vs[i], vs[(i + 1) % n]);
        c += (p + q) * cross(p, q);
    }
    c / (3.0 * a2)
}

/// Centroidal moment of inertia of the outline as a uniform plate of mass `mass`.
pub fn plate_inertia(vs: &[DVec2], mass: f64) -> f64 {
    let n = vs.len();
    let a2 = twice_area(vs);
    if n < 3 || a2 == 0.0 {
        return 0.0;
    }
    let c = centroid(vs);
    // Polar second moment about the centroid: sum over edges of
    // cross(p, q) (p.p + p.q + q.q) / 12, with the vertices taken about the centroid.
    let mut j = 0.0;
    for i in 0..n {
        let (p, q) = (vs[i] - c, vs[(i + 1) % n] - c);
        j += cross(p, q) * (p.dot(p) + p.dot(q) + q.dot(q));
    }
    let j = j / 12.0;
    mass * j / (0.5 * a2)
}

/// The largest squared distance from `p` to a vertex (the farthest point of a polygon
/// from any point is a vertex).
pub fn farthest_sq(vs: &[DVec2], p: DVec2) -> f64 {
    vs.iter()
        .map(|v| (*v - p).length_squared())
        .fold(0.0, f64::max)
}

/// Orientation of `c` relative to the line `a -> b`: > 0 left, < 0 right.
fn orient(a: DVec2, b: DVec2, c: DVec2) -> f64 {
    cross(b - a, c - a)
}

/// Whether `c`, collinear with `a`-`b`, lies within the segment's box.
fn on_segment(a: DVec2, b: DVec2, c: DVec2) -> bool {
    c.x >= a.x.min(b.x) && c.x <= a.x.max(b.x) && c.y >= a.y.min(b.y) && c.y <= a.y.max(b.y)
}

/// Whether the closed segments `p1-p2` and `q1-q2` share a point (crossing or touching).
fn segments_meet(p1: DVec2, p2: DVec2, q1: DVec2, q2: DVec2) -> bool {
    let d1 = orient(q1, q2, p1);
    let d2 = orient(q1, q2, p2);
    let d3 = orient(p1, p2, q1);
    let d4 = orient(p1, p2, q2);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    (d1 == 0.0 && on_segment(q1, q2, p1))
        || (d2 == 0.0 && on_segment(q1, q2, p2))
        || (d3 == 0.0 && on_segment(p1, p2, q1))
        || (d4 == 0.0 && on_segment(p1, p2, q2))
}

/// Why an outline is not a simple polygon: two vertices coincide, an edge folds back on
/// the one before it, or two edges meet. `None` if it is simple.
pub fn not_simple(vs: &[DVec2]) -> Option<String> {
    let n = vs.len();
    for i in 0..n {
        let (a, b, c) = (vs[i], vs[(i + 1) % n], vs[(i + 2) % n]);
        if a == b {
            return Some(format!("vertices {i} and {} coincide", (i + 1) % n));
        }
        if n > 2 && orient(a, b, c) == 0.0 && (b - a).dot(c - b) < 0.0 {
            return Some(format!("it folds back on itself at vertex {}", (i + 1) % n));
        }
    }
    for i in 0..n {
        for j in i + 2..n {
            // Edges i and j are neighbours when they share a vertex (j = i+1 mod n).
            if i == 0 && j == n - 1 {
                continue;
            }
            let (p1, p2) = (vs[i], vs[(i + 1) % n]);
            let (q1, q2) = (vs[j], vs[(j + 1) % n]);
            if segments_meet(p1, p2, q1, q2) {
                return Some(format!(
                    "edge {i}-{} meets edge {j}-{}",
                    (i + 1) % n,
                    (j + 1) % n
                ));
            }
        }
    }
    None
}

/// Whether `p` is inside the polygon (crossing number; points on the boundary may go
/// either way).
pub fn contains(vs: &[DVec2], p: DVec2) -> bool {
    let n = vs.len();
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (vs[i], vs[(i + 1) % n]);
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y);
            if p.x < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// Distance from `p` to the segment `a-b`.
fn segment_distance(a: DVec2, b: DVec2, p: DVec2) -> f64 {
    let d = b - a;
    let l2 = d.length_squared();
    let t = if l2 > 0.0 {
        ((p - a).dot(d) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + d * t - p).length()
}

/// Distance from `p` to the polygon's boundary.
pub fn boundary_distance(vs: &[DVec2], p: DVec2) -> f64 {
    let n = vs.len();
    (0..n)
        .map(|i| segment_distance(vs[i], vs[(i + 1) % n], p))
        .fold(f64::INFINITY, f64::min)
}

/// How far `p` lies outside the polygon (0 inside).
pub fn outside_by(vs: &[DVec2], p: DVec2) -> f64 {
    if contains(vs, p) {
        0.0
    } else {
        boundary_distance(vs, p)
    }
}

/// How far `p` lies outside the polygon's convex hull (0 inside or on it).
pub fn outside_hull_by(vs: &[DVec2], p: DVec2) -> f64 {
    let h = hull(vs);
    if h.len() < 3 {
        return boundary_distance(&h, p);
    }
    // Counter-clockwise hull: inside iff left of (or on) every edge.
    let n = h.len();
    let inside = (0..n).all(|i| orient(h[i], h[(i + 1) % n], p) >= 0.0);
    if inside {
        0.0
    } else {
        boundary_distance(&h, p)
    }
}

/// Convex hull, counter-clockwise (Andrew's monotone chain, `n log n`).
fn hull(vs: &[DVec2]) -> Vec<DVec2> {
    let mut pts: Vec<DVec2> = vs.to_vec();
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let mut h: Vec<DVec2> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = h.len();
        let it: Box<dyn Iterator<Item = &DVec2>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in it {
            while h.len() >= start + 2 && orient(h[h.len() - 2], h[h.len() - 1], p) <= 0.0 {
                h.pop();
            }
            h.push(p);
        }
        h.pop();
    }
    h
}

/// An axis-aligned box.
#[derive(Debug, Clone, Copy)]
pub struct Aabb {
    /// Lower corner.
    pub min: DVec2,
    /// Upper corner.
    pub max: DVec2,
}

/// The box of a set of points.
pub fn aabb(vs: &[DVec2]) -> Aabb {
    let mut b = Aabb {
        min: DVec2::splat(f64::INFINITY),
        max: DVec2::splat(f64::NEG_INFINITY),
    };
    for v in vs {
        b.min = b.min.min(*v);
        b.max = b.max.max(*v);
    }
    b
}

/// The outline's vertices moved by `pose`.
pub fn placed(vs: &[DVec2], pose: &Pose) -> Vec<DVec2> {
    vs.iter().map(|v| pose.transform(*v)).collect()
}

/// Whether the interiors of two simple polygons overlap by more than `tol` (m): an edge
/// of one properly crosses an edge of the other, or a point of one (a vertex, or an
/// edge's midpoint moved a little inwards) lies inside the other farther than `tol`
/// from its boundary. Polygons that only touch (side by side) do not overlap.
pub fn overlap(a: &[DVec2], b: &[DVec2], tol: f64) -> bool {
    let (ba, bb) = (aabb(a), aabb(b));
    if ba.min.x > bb.max.x - tol
        || bb.min.x > ba.max.x - tol
        || ba.min.y > bb.max.y - tol
        || bb.min.y > ba.max.y - tol
    {
        return false;
    }
    let (na, nb) = (a.len(), b.len());
    for i in 0..na {
        let (p1, p2) = (a[i], a[(i + 1) % na]);
        let lp = (p2 - p1).length();
        for j in 0..nb {
            let (q1, q2) = (b[j], b[(j + 1) % nb]);
            let lq = (q2 - q1).length();
            if lp == 0.0 || lq == 0.0 {
                continue;
            }
            // Signed distances of each segment's ends from the other's line.
            let d1 = orient(q1, q2, p1) / lq;
            let d2 = orient(q1, q2, p2) / lq;
            let d3 = orient(p1, p2, q1) / lp;
            let d4 = orient(p1, p2, q2) / lp;
            if ((d1 > tol && d2 < -tol) || (d1 < -tol && d2 > tol))
                && ((d3 > tol && d4 < -tol) || (d3 < -tol && d4 > tol))
            {
                return true;
            }
        }
    }
    probes_inside(a, b, tol) || probes_inside(b, a, tol)
}

/// Whether a probe point of `a` lies inside `b`, farther than `tol` from its boundary.
fn probes_inside(a: &[DVec2], b: &[DVec2], tol: f64) -> bool {
    let n = a.len();
    let ccw = twice_area(a) > 0.0;
    let inside = |p: DVec2| contains(b, p) && boundary_distance(b, p) > tol;
    for i in 0..n {
        let (p, q) = (a[i], a[(i + 1) % n]);
        if inside(p) {
            return true;
        }
        let d = q - p;
        let l = d.length();
        if l == 0.0 {
            continue;
        }
        let inward = if ccw { perp(d) } else { -perp(d) } / l;
        if inside((p + q) * 0.5 + inward * (10.0 * tol).min(0.25 * l)) {
            return true;
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<DVec2> {
        vec![
            DVec2::new(x0, y0),
            DVec2::new(x1, y0),
            DVec2::new(x1, y1),
            DVec2::new(x0, y1),
        ]
    }

    #[test]
    fn area_centroid_and_plate_inertia_of_a_rectangle() {
        let r = rect(-0.46, -0.22, 0.02, 0.22);
        assert!((area(&r) - 0.48 * 0.44).abs() < 1e-12);
        assert!((centroid(&r) - DVec2::new(-0.22, 0.0)).length() < 1e-12);
        // The default robot base: 18 kg, 0.636 kg m^2.
        assert!((plate_inertia(&r, 18.0) - 0.636).abs() < 1e-9);
        let mut cw = r.clone();
        cw.reverse();
        assert!((plate_inertia(&cw, 18.0) - 0.636).abs() < 1e-9);
    }

    #[test]
    fn simple_and_not_simple_outlines() {
        assert!(not_simple(&rect(0.0, 0.0, 1.0, 1.0)).is_none());
        let bow = [
            DVec2::new(0.0, 0.0),
            DVec2::new(1.0, 1.0),
            DVec2::new(1.0, 0.0),
            DVec2::new(0.0, 1.0),
        ];
        assert!(not_simple(&bow).unwrap().contains("meets"));
        let dup = [
            DVec2::new(0.0, 0.0),
            DVec2::new(0.0, 0.0),
            DVec2::new(1.0, 0.0),
        ];
        assert!(not_simple(&dup).unwrap().contains("coincide"));
        let fold = [
            DVec2::new(0.0, 0.0),
            DVec2::new(2.0, 0.0),
            DVec2::new(1.0, 0.0),
            DVec2::new(1.0, 1.0),
        ];
        assert!(not_simple(&fold).is_some());
    }

    #[test]
    fn overlap_touching_and_nesting() {
        let a = rect(0.0, 0.0, 1.0, 1.0);
        assert!(overlap(&a, &a, 1e-6), "identical");
        assert!(overlap(&a, &rect(0.5, 0.5, 2.0, 2.0), 1e-6), "crossing");
        assert!(overlap(&a, &rect(0.2, 0.2, 0.8, 0.8), 1e-6), "nested");
        assert!(overlap(&rect(0.2, 0.2, 0.8, 0.8), &a, 1e-6), "nested");
        assert!(
            !overlap(&a, &rect(1.0, 0.0, 2.0, 1.0), 1e-6),
            "side by side"
        );
        assert!(
            !overlap(&a, &rect(1.0, 1.0, 2.0, 2.0), 1e-6),
            "corner to corner"
        );
        assert!(!overlap(&a, &rect(3.0, 0.0, 4.0, 1.0), 1e-6), "apart");
        // A cross: no vertex of either inside the other.
        assert!(overlap(
            &rect(-1.0, -0.1, 1.0, 0.1),
            &rect(-0.1, -1.0, 0.1, 1.0),
            1e-6
        ));
    }

    #[test]
    fn hull_containment() {
        let l = [
            DVec2::new(0.0, 0.0),
            DVec2::new(2.0, 0.0),
            DVec2::new(2.0, 1.0),
            DVec2::new(1.0, 1.0),
            DVec2::new(1.0, 2.0),
            DVec2::new(0.0, 2.0),
        ];
        // In the notch of the L: outside the outline, inside its hull.
        let p = DVec2::new(1.4, 1.4);
        assert!(outside_by(&l, p) > 0.0);
        assert_eq!(outside_hull_by(&l, p), 0.0);
        assert!(outside_hull_by(&l, DVec2::new(3.0, 0.5)) > 0.9);
    }
}
