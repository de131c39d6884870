//! Vectors, grid directions and the primitive shapes furniture is built from, with their ray
//! intersections.

pub(super) const EPS: f32 = 1e-4;

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct V3 {
    pub(super) x: f32,
    pub(super) y: f32,
    pub(super) z: f32,
}

pub(super) const fn v3(x: f32, y: f32, z: f32) -> V3 {
    V3 { x, y, z }
}

impl V3 {
    pub(super) fn dot(self, o: V3) -> f32 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    pub(super) fn add(self, o: V3) -> V3 {
        v3(self.x + o.x, self.y + o.y, self.z + o.z)
    }
    pub(super) fn sub(self, o: V3) -> V3 {
        v3(self.x - o.x, self.y - o.y, self.z - o.z)
    }
    pub(super) fn mul(self, k: f32) -> V3 {
        v3(self.x * k, self.y * k, self.z * k)
    }
    pub(super) fn len(self) -> f32 {
        self.dot(self).sqrt()
    }
}

/// Grid directions; N is +z (up the map), E is +x.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Dir {
    N,
    E,
    S,
    W,
}

impl Dir {
    pub(super) const ALL: [Dir; 4] = [Dir::S, Dir::N, Dir::W, Dir::E];

    /// (dx, dz) in cells.
    pub(super) fn delta(self) -> (i64, i64) {
        match self {
            Dir::N => (0, 1),
            Dir::E => (1, 0),
            Dir::S => (0, -1),
            Dir::W => (-1, 0),
        }
    }

    pub(super) fn opposite(self) -> Dir {
        match self {
            Dir::N => Dir::S,
            Dir::E => Dir::W,
            Dir::S => Dir::N,
            Dir::W => Dir::E,
        }
    }
}

#[derive(Debug, Clone, Copy)]
pub(super) enum Shape {
    Cuboid {
        lo: V3,
        hi: V3,
    },
    /// Vertical cylinder.
    Cylinder {
        cx: f32,
        cz: f32,
        r: f32,
        y0: f32,
        y1: f32,
    },
    Sphere {
        c: V3,
        r: f32,
    },
}

/// Nearest intersection with `t` in (EPS, t_max), and the outward normal there.
pub(super) fn hit_shape(shape: &Shape, o: V3, d: V3, t_max: f32) -> Option<(f32, V3)> {
    match *shape {
        Shape::Cuboid { lo, hi } => {
            let mut t_near = f32::NEG_INFINITY;
            let mut t_far = f32::INFINITY;
            let mut normal = v3(0.0, 0.0, 0.0);
            for axis in 0..3 {
                let (oa, da, la, ha) = match axis {
                    0 => (o.x, d.x, lo.x, hi.x),
                    1 => (o.y, d.y, lo.y, hi.y),
                    _ => (o.z, d.z, lo.z, hi.z),
                };
                if da == 0.0 {
                    if oa < la || oa > ha {
                        return None;
                    }
                    continue;
                }
                let inv = 1.0 / da;
                let (mut t0, mut t1) = ((la - oa) * inv, (ha - oa) * inv);
                if t0 > t1 {
                    std::mem::swap(&mut t0, &mut t1);
                }
                if t0 > t_near {
                    t_near = t0;
                    let s = -da.signum();
                    normal = match axis {
                        0 => v3(s, 0.0, 0.0),
                        1 => v3(0.0, s, 0.0),
                        _ => v3(0.0, 0.0, s),
                    };
                }
                t_far = t_far.min(t1);
            }
            (t_near <= t_far && t_near > EPS && t_near < t_max).then_some((t_near, normal))
        }
        Shape::Cylinder { cx, cz, r, y0, y1 } => {
            let mut best: Option<(f32, V3)> = None;
            let (ox, oz) = (o.x - cx, o.z - cz);
            let a = d.x * d.x + d.z * d.z;
            if a > 0.0 {
                let b = ox * d.x + oz * d.z;
                let c = ox * ox + oz * oz - r * r;
                let disc = b * b - a * c;
                if disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / a;
                    if t > EPS && t < t_max {
                        let y = o.y + t * d.y;
                        if y >= y0 && y <= y1 {
                            let (px, pz) = (ox + t * d.x, oz + t * d.z);
                            best = Some((t, v3(px / r, 0.0, pz / r)));
                        }
                    }
                }
            }
            let cap = |plane: f32, up: f32| -> Option<(f32, V3)> {
                let t = (plane - o.y) / d.y;
                let (px, pz) = (ox + t * d.x, oz + t * d.z);
                (t > EPS && t < t_max && px * px + pz * pz <= r * r)
                    .then_some((t, v3(0.0, up, 0.0)))
            };
            let capped = if d.y < 0.0 && o.y > y1 {
                cap(y1, 1.0)
            } else if d.y > 0.0 && o.y < y0 {
                cap(y0, -1.0)
            } else {
                None
            };
            match (best, capped) {
                (Some(s), Some(c)) => Some(if c.0 < s.0 { c } else { s }),
                (s, c) => s.or(c),
            }
        }
        Shape::Sphere { c, r } => {
            let oc = o.sub(c);
            let a = d.dot(d);
            let b = oc.dot(d);
            let cc = oc.dot(oc) - r * r;
            let disc = b * b - a * cc;
            if disc < 0.0 {
                return None;
            }
            let t = (-b - disc.sqrt()) / a;
            (t > EPS && t < t_max).then(|| {
                let p = oc.add(d.mul(t));
                (t, p.mul(1.0 / r))
            })
        }
    }
}
