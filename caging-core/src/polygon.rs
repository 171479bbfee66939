//! Convex polygons in a body frame (the object O and polygonal robot footprints).

use glam::DVec2;

/// Smallest area accepted; below this a polygon is numerically a segment or a point.
const MIN_AREA: f64 = 1e-9;

/// Why a vertex list is not a valid convex polygon.
#[derive(Debug, thiserror::Error, PartialEq, Clone)]
pub enum PolygonError {
    /// Fewer than three vertices.
    #[error("a polygon needs at least 3 vertices, got {count}")]
    TooFewVertices {
        /// How many were given.
        count: usize,
    },
    /// A NaN or infinite coordinate.
    #[error("vertex {index} has a non-finite coordinate")]
    NonFinite {
        /// The vertex.
        index: usize,
    },
    /// Clockwise order (the rest of the library assumes counter-clockwise).
    #[error("vertices are ordered clockwise; counter-clockwise is required")]
    Clockwise,
    /// A reflex or collinear corner.
    #[error("vertex {index} makes the polygon non-convex (reflex or collinear corner)")]
    NotConvex {
        /// The corner's vertex.
        index: usize,
    },
    /// Numerically a segment or a point.
    #[error("polygon is degenerate: area {area} is not above {MIN_AREA}")]
    Degenerate {
        /// Its area (m²).
        area: f64,
    },
    /// All left turns, but winding more than once (a star).
    #[error("polygon winds around its interior more than once (self-intersecting)")]
    SelfIntersecting,
    /// [`ConvexPolygon::regular`] with fewer than three sides.
    #[error("a regular polygon needs at least 3 sides, got {sides}")]
    TooFewSides {
        /// How many were asked for.
        sides: usize,
    },
    /// A size that is not finite and positive.
    #[error("dimension `{name}` must be finite and positive, got {value}")]
    BadDimension {
        /// Which dimension.
        name: &'static str,
        /// Its value (m).
        value: f64,
    },
}

/// A strictly convex polygon, vertices counter-clockwise, in its own body frame
/// (the reference point is the frame origin, which need not be the centroid).
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexPolygon {
    vertices: Vec<DVec2>,
}

fn cross(a: DVec2, b: DVec2) -> f64 {
    a.x * b.y - a.y * b.x
}

fn signed_area(v: &[DVec2]) -> f64 {
    let n = v.len();
    (0..n).map(|i| cross(v[i], v[(i + 1) % n])).sum::<f64>() * 0.5
}

impl ConvexPolygon {
    /// Validates and wraps a CCW vertex list.
    pub fn new(vertices: Vec<DVec2>) -> Result<Self, PolygonError> {
        let n = vertices.len();
        if n < 3 {
            return Err(PolygonError::TooFewVertices { count: n });
        }
        if let Some(index) = vertices.iter().position(|v| !v.is_finite()) {
            return Err(PolygonError::NonFinite { index });
        }
        let area = signed_area(&vertices);
        if area.abs() <= MIN_AREA {
            return Err(PolygonError::Degenerate { area: area.abs() });
        }
        // Scale-aware tolerance so a collinear triple is caught whatever the units.
        let scale = vertices
            .iter()
            .map(|v| v.length_squared())
            .fold(0.0, f64::max);
        let eps = 1e-12 * scale.max(1e-12);
        let mut turns_left = 0usize;
        let mut turns_right = 0usize;
        let mut first_bad_left = None;
        let mut first_bad_right = None;
        for i in 0..n {
            let prev = vertices[(i + n - 1) % n];
            let cur = vertices[i];
            let next = vertices[(i + 1) % n];
            let c = cross(cur - prev, next - cur);
            if c > eps {
                turns_left += 1;
                first_bad_right.get_or_insert(i);
            } else if c < -eps {
                turns_right += 1;
                first_bad_left.get_or_insert(i);
            } else {
                return Err(PolygonError::NotConvex { index: i });
            }
        }
        if turns_right == n {
            return Err(PolygonError::Clockwise);
        }
        if turns_right > 0 {
            // Mixed turns: report the corner that disagrees with the overall orientation.
            let index = if area > 0.0 {
                first_bad_left
            } else {
                first_bad_right
            };
            return Err(PolygonError::NotConvex {
                index: index.unwrap_or(0),
            });
        }
        debug_assert_eq!(turns_left, n);
        // All left turns but a total turning of more than 2π: a star-like self-intersection.
        let total: f64 = (0..n)
            .map(|i| {
                let a = vertices[(i + 1) % n] - vertices[i];
                let b = vertices[(i + 2) % n] - vertices[(i + 1) % n];
                cross(a, b).atan2(a.dot(b))
            })
            .sum();
        if total > 2.0 * std::f64::consts::PI + 1e-6 {
            return Err(PolygonError::SelfIntersecting);
        }
        Ok(Self { vertices })
    }

    /// Body-frame vertices, counter-clockwise.
    pub fn vertices(&self) -> &[DVec2] {
        &self.vertices
    }

    /// Regular polygon centred at the origin with a vertex on +x.
    pub fn regular(sides: usize, circumradius: f64) -> Result<Self, PolygonError> {
        if sides < 3 {
            return Err(PolygonError::TooFewSides { sides });
        }
        if !(circumradius.is_finite() && circumradius > 0.0) {
            return Err(PolygonError::BadDimension {
                name: "circumradius",
                value: circumradius,
            });
        }
        let step = std::f64::consts::TAU / sides as f64;
        Self::new(
            (0..sides)
                .map(|k| DVec2::from_angle(step * k as f64) * circumradius)
                .collect(),
        )
    }

    /// Rectangle centred at the origin, `length` along +x and `width` along +y.
    pub fn rectangle(length: f64, width: f64) -> Result<Self, PolygonError> {
        for (name, value) in [("length", length), ("width", width)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(PolygonError::BadDimension { name, value });
            }
        }
        let (a, b) = (length * 0.5, width * 0.5);
        Self::new(vec![
            DVec2::new(-a, -b),
            DVec2::new(a, -b),
            DVec2::new(a, b),
            DVec2::new(-a, b),
        ])
    }

    /// Area (m²), positive for the counter-clockwise order.
    pub fn area(&self) -> f64 {
        signed_area(&self.vertices)
    }

    /// Centroid of the area, body frame.
    pub fn centroid(&self) -> DVec2 {
        let v = &self.vertices;
        let n = v.len();
        let mut acc = DVec2::ZERO;
        for i in 0..n {
            let (a, b) = (v[i], v[(i + 1) % n]);
            acc += (a + b) * cross(a, b);
        }
        acc / (6.0 * self.area())
    }

    /// Largest vertex distance from the body-frame origin (the reference point).
    pub fn circumradius(&self) -> f64 {
        self.vertices.iter().map(|v| v.length()).fold(0.0, f64::max)
    }

    /// Distance from `point` (inside the polygon) to the nearest edge line: the radius of the
    /// largest disc about `point` inside the polygon.
    pub fn inradius_about(&self, point: DVec2) -> f64 {
        let v = &self.vertices;
        let n = v.len();
        (0..n)
            .map(|i| {
                let (a, b) = (v[i], v[(i + 1) % n]);
                let e = b - a;
                (e.perp_dot(point - a) / e.length()).abs()
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Largest projection onto `dir` (support function h_O(dir)); `dir` need not be unit.
    pub fn support(&self, dir: DVec2) -> f64 {
        self.vertices
            .iter()
            .map(|v| v.dot(dir))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// World-frame vertices at pose (position, theta).
    pub fn transformed(&self, position: DVec2, theta: f64) -> Vec<DVec2> {
        let r = DVec2::from_angle(theta);
        self.vertices
            .iter()
            .map(|&v| position + r.rotate(v))
            .collect()
    }

    /// Writes the world-frame vertices into `out` (no allocation); returns the count written.
    pub fn transform_into(&self, position: DVec2, theta: f64, out: &mut [DVec2]) -> usize {
        let r = DVec2::from_angle(theta);
        let n = self.vertices.len().min(out.len());
        for (o, &v) in out.iter_mut().zip(&self.vertices) {
            *o = position + r.rotate(v);
        }
        n
    }

    /// Whether a body-frame point is inside or on the boundary.
    pub fn contains(&self, p: DVec2) -> bool {
        let v = &self.vertices;
        let n = v.len();
        (0..n).all(|i| cross(v[(i + 1) % n] - v[i], p - v[i]) >= -1e-12)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rectangle_and_regular() {
        let r = ConvexPolygon::rectangle(2.0, 1.0).unwrap();
        assert!((r.area() - 2.0).abs() < 1e-12);
        assert!(r.centroid().length() < 1e-12);
        assert!((r.circumradius() - 1.25f64.sqrt()).abs() < 1e-12);
        let h = ConvexPolygon::regular(6, 1.0).unwrap();
        assert!((h.area() - 1.5 * 3f64.sqrt()).abs() < 1e-12);
        let w = r.transformed(DVec2::new(1.0, 0.0), std::f64::consts::FRAC_PI_2);
        assert!((w[0] - DVec2::new(1.5, -1.0)).length() < 1e-12);
    }

    #[test]
    fn bad_polygons() {
        let p = |v: &[(f64, f64)]| {
            ConvexPolygon::new(v.iter().map(|&(x, y)| DVec2::new(x, y)).collect())
        };
        assert_eq!(
            p(&[(0.0, 0.0), (1.0, 0.0)]),
            Err(PolygonError::TooFewVertices { count: 2 })
        );
        assert_eq!(
            p(&[(0.0, 0.0), (f64::NAN, 0.0), (0.0, 1.0)]),
            Err(PolygonError::NonFinite { index: 1 })
        );
        assert_eq!(
            p(&[(0.0, 0.0), (0.0, 1.0), (1.0, 0.0)]),
            Err(PolygonError::Clockwise)
        );
        assert_eq!(
            p(&[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (1.0, 1.0)]),
            Err(PolygonError::NotConvex { index: 1 })
        );
        assert_eq!(
            p(&[(0.0, 0.0), (2.0, 0.0), (1.0, 0.5), (2.0, 2.0), (0.0, 2.0)]),
            Err(PolygonError::NotConvex { index: 2 })
        );
        assert!(matches!(
            p(&[(0.0, 0.0), (1.0, 0.0), (1.0, 1e-10)]),
            Err(PolygonError::Degenerate { .. })
        ));
        // Pentagram: all left turns, winds twice.
        let star: Vec<DVec2> = (0..5)
            .map(|k| DVec2::from_angle(k as f64 * 2.0 * std::f64::consts::TAU / 5.0))
            .collect();
        assert_eq!(
            ConvexPolygon::new(star),
            Err(PolygonError::SelfIntersecting)
        );
        let msg = PolygonError::NotConvex { index: 2 }.to_string();
        assert_eq!(
            msg,
            "vertex 2 makes the polygon non-convex (reflex or collinear corner)"
        );
    }
}
