//! Resolved object parameters and the primitives they are built from.
//!
//! Every object is built in its body frame — origin on the floor under its centre, x along its
//! heading, y to its left, z up — with its lowest point at z = 0; the scene then turns it by its
//! yaw and lifts it to its pose.

use nalgebra::{Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use super::shape::{Shape, rotation};

/// One of the four body builds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Build {
    /// Tall and thin: 1.82 m, girth 0.85.
    Slim,
    /// 1.75 m, girth 1.0.
    Average,
    /// Heavy-set: 1.80 m, girth 1.3.
    Broad,
    /// A child of about ten: 1.35 m, girth 0.8, a larger head for its height.
    Child,
}

impl Build {
    /// All four, in a fixed order (for drawing one at random).
    pub const ALL: [Build; 4] = [Build::Slim, Build::Average, Build::Broad, Build::Child];

    /// Standing height (m) and girth (a factor on every width, depth and limb radius).
    pub fn dimensions(self) -> (f64, f64) {
        match self {
            Build::Slim => (1.82, 0.85),
            Build::Average => (1.75, 1.0),
            Build::Broad => (1.80, 1.3),
            Build::Child => (1.35, 0.8),
        }
    }

    fn head_scale(self) -> f64 {
        if self == Build::Child { 1.3 } else { 1.0 }
    }
}

/// One of the postures a human can hold.
///
/// The first four are everyday standing postures that differ only a little — arms hanging or
/// hands held in front, weight on one leg, a short step — which is what the thesis's corpus two
/// has: "four different persons in slightly varied stances" (§5.1.2), people upright and in
/// view whose arms are where they happen to be ("the spin images are affected by the exact
/// position of the arms", §5.2). The last four are wide postures for other worlds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stance {
    /// Upright, arms hanging.
    Standing,
    /// Weight on the right leg, the left knee relaxed, arms hanging a little away from the body.
    AtEase,
    /// Upright, elbows bent so that the hands are held in front at waist height (as when holding
    /// a phone or clasping them).
    HandsInFront,
    /// A short step (feet about a quarter of a metre apart front to back), arms swinging a little.
    SmallStep,
    /// Both arms stretched up.
    ArmsRaised,
    /// The right arm held out sideways, level with the shoulder.
    ArmOut,
    /// Mid-stride, left leg forward, arms swinging.
    Walking,
    /// Both arms held out forward.
    Reaching,
}

impl Stance {
    /// All eight, in a fixed order (for drawing one at random).
    pub const ALL: [Stance; 8] = [
        Stance::Standing,
        Stance::AtEase,
        Stance::HandsInFront,
        Stance::SmallStep,
        Stance::ArmsRaised,
        Stance::ArmOut,
        Stance::Walking,
        Stance::Reaching,
    ];

    /// The everyday standing postures (thesis corpus two's "slightly varied stances").
    pub const EVERYDAY: [Stance; 4] = [
        Stance::Standing,
        Stance::AtEase,
        Stance::HandsInFront,
        Stance::SmallStep,
    ];

    /// The joint angles of this posture.
    pub fn joints(self) -> Joints {
        let hanging = Arm {
            flexion: 0.0,
            abduction: 6.0,
            elbow: 8.0,
        };
        let straight = Leg {
            flexion: 0.0,
            knee: 0.0,
        };
        let both = |arm: Arm| Joints {
            left_arm: arm,
            right_arm: arm,
            left_leg: straight,
            right_leg: straight,
        };
        match self {
            Stance::Standing => both(hanging),
            Stance::AtEase => Joints {
                left_leg: Leg {
                    flexion: 8.0,
                    knee: 16.0,
                },
                ..both(Arm {
                    flexion: 0.0,
                    abduction: 9.0,
                    elbow: 12.0,
                })
            },
            Stance::HandsInFront => both(Arm {
                flexion: 10.0,
                abduction: 4.0,
                elbow: 45.0,
            }),
            Stance::SmallStep => Joints {
                left_arm: Arm {
                    flexion: -6.0,
                    abduction: 6.0,
                    elbow: 10.0,
                },
                right_arm: Arm {
                    flexion: 8.0,
                    abduction: 6.0,
                    elbow: 14.0,
                },
                left_leg: Leg {
                    flexion: 10.0,
                    knee: 2.0,
                },
                right_leg: Leg {
                    flexion: -6.0,
                    knee: 6.0,
                },
            },
            Stance::ArmsRaised => both(Arm {
                flexion: 170.0,
                abduction: 12.0,
                elbow: 5.0,
            }),
            Stance::ArmOut => Joints {
                right_arm: Arm {
                    flexion: 0.0,
                    abduction: 90.0,
                    elbow: 0.0,
                },
                ..both(hanging)
            },
            Stance::Walking => Joints {
                left_arm: Arm {
                    flexion: -20.0,
                    abduction: 6.0,
                    elbow: 15.0,
                },
                right_arm: Arm {
                    flexion: 22.0,
                    abduction: 6.0,
                    elbow: 25.0,
                },
                left_leg: Leg {
                    flexion: 22.0,
                    knee: 8.0,
                },
                right_leg: Leg {
                    flexion: -15.0,
                    knee: 20.0,
                },
            },
            Stance::Reaching => both(Arm {
                flexion: 85.0,
                abduction: 8.0,
                elbow: 10.0,
            }),
        }
    }
}

/// Shoulder and elbow angles of one arm, degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Arm {
    /// Forward raise from hanging (90 = pointing forward, 180 = straight up, negative = back).
    pub flexion: f64,
    /// Sideways raise away from the body (90 = level with the shoulder).
    pub abduction: f64,
    /// Further forward bend of the forearm.
    pub elbow: f64,
}

/// Hip and knee angles of one leg, degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Leg {
    /// Forward swing of the thigh from vertical (negative = back).
    pub flexion: f64,
    /// Backward bend of the shin from the thigh's line.
    pub knee: f64,
}

/// The joint angles of a human.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Joints {
    /// Left arm (+y side).
    pub left_arm: Arm,
    /// Right arm (−y side).
    pub right_arm: Arm,
    /// Left leg.
    pub left_leg: Leg,
    /// Right leg.
    pub right_leg: Leg,
}

impl Joints {
    /// Every angle, for jittering them all alike.
    pub(crate) fn angles_mut(&mut self) -> [&mut f64; 10] {
        let Joints {
            left_arm: la,
            right_arm: ra,
            left_leg: ll,
            right_leg: rl,
        } = self;
        [
            &mut la.flexion,
            &mut la.abduction,
            &mut la.elbow,
            &mut ra.flexion,
            &mut ra.abduction,
            &mut ra.elbow,
            &mut ll.flexion,
            &mut ll.knee,
            &mut rl.flexion,
            &mut rl.knee,
        ]
    }
}

/// A resolved human: build, posture and the numbers they came to after jitter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Human {
    /// The build it was made from.
    pub build: Build,
    /// The posture it was made from.
    pub stance: Stance,
    /// Standing height, metres.
    pub height: f64,
    /// Factor on every width, depth and limb radius.
    pub girth: f64,
    /// Joint angles.
    pub joints: Joints,
}

/// A resolved four-legged chair, metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Chair {
    /// Height of the seat's top surface.
    pub seat_height: f64,
    /// Seat extent across.
    pub seat_width: f64,
    /// Seat extent front to back.
    pub seat_depth: f64,
    /// Backrest top above the seat.
    pub back_height: f64,
}

/// A resolved swivel chair, metres and degrees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwivelChair {
    /// Height of the seat's top surface.
    pub seat_height: f64,
    /// Seat extent across.
    pub seat_width: f64,
    /// Seat extent front to back.
    pub seat_depth: f64,
    /// Backrest top above the seat.
    pub back_height: f64,
    /// Column-to-caster distance.
    pub base_radius: f64,
    /// First base arm's angle from the heading.
    pub base_yaw: f64,
    /// Backward lean of the backrest.
    pub back_tilt: f64,
}

/// What an object is, with every dimension resolved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "snake_case")]
pub enum ShapeParams {
    /// The plane z = 0.
    Floor,
    /// A vertical rectangle; its pose is its midpoint on the floor, yaw along its length.
    Wall {
        /// Length along the floor.
        length: f64,
        /// Height.
        height: f64,
    },
    /// An oriented box.
    Box {
        /// Length, width, height.
        size: [f64; 3],
    },
    /// A ball, optionally on a string to the floor.
    Sphere {
        /// Radius.
        radius: f64,
        /// Whether a string runs down to the floor.
        tether: bool,
    },
    /// An upright cylinder.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Height.
        height: f64,
    },
    /// A person.
    Human(Human),
    /// A four-legged chair.
    Chair(Chair),
    /// An office chair.
    SwivelChair(SwivelChair),
}

/// Radius of a balloon's string.
const TETHER_RADIUS: f64 = 0.002;

fn cuboid(center: [f64; 3], size: [f64; 3], rot: Matrix3<f64>) -> Shape {
    Shape::Cuboid {
        center: Point3::from(center),
        rot,
        half: Vector3::from(size) / 2.0,
    }
}

fn upright_cylinder(center: [f64; 3], radius: f64, height: f64) -> Shape {
    Shape::Cylinder {
        center: Point3::from(center),
        rot: Matrix3::identity(),
        radius,
        half_height: height / 2.0,
    }
}

impl ShapeParams {
    /// The object's primitives in its body frame. `lift` is the pose's height, which only a
    /// tethered ball needs (its string reaches down to the floor).
    pub fn primitives(&self, lift: f64) -> Vec<Shape> {
        match self {
            ShapeParams::Floor => vec![Shape::Plane {
                normal: Vector3::z(),
                offset: 0.0,
            }],
            ShapeParams::Wall { length, height } => vec![Shape::Rect {
                center: Point3::new(0.0, 0.0, height / 2.0),
                // Local x along the wall, local y up, local z (the normal) across it.
                rot: Matrix3::from_columns(&[Vector3::x(), Vector3::z(), -Vector3::y()]),
                half: [length / 2.0, height / 2.0],
            }],
            ShapeParams::Box { size } => vec![cuboid(
                [0.0, 0.0, size[2] / 2.0],
                *size,
                Matrix3::identity(),
            )],
            ShapeParams::Sphere { radius, tether } => {
                let mut v = vec![Shape::Sphere {
                    center: Point3::new(0.0, 0.0, *radius),
                    radius: *radius,
                }];
                if *tether && lift > 0.0 {
                    v.push(upright_cylinder(
                        [0.0, 0.0, -lift / 2.0],
                        TETHER_RADIUS,
                        lift,
                    ));
                }
                v
            }
            ShapeParams::Cylinder { radius, height } => {
                vec![upright_cylinder([0.0, 0.0, height / 2.0], *radius, *height)]
            }
            ShapeParams::Human(h) => human(h),
            ShapeParams::Chair(c) => chair(c),
            ShapeParams::SwivelChair(c) => swivel_chair(c),
        }
    }
}

/// Direction of a limb from its root: hanging down, raised forward by `flexion` and sideways
/// (towards `side`, +1 left, −1 right) by `abduction`, both in degrees.
fn limb(flexion: f64, abduction: f64, side: f64) -> Vector3<f64> {
    let (b, a) = (flexion.to_radians(), abduction.to_radians());
    Vector3::new(b.sin() * a.cos(), side * a.sin(), -b.cos() * a.cos())
}

/// Body proportions as fractions of standing height (adult anthropometric averages, rounded).
fn human(h: &Human) -> Vec<Shape> {
    let hh = h.height;
    let g = h.girth;
    let head_scale = h.build.head_scale();
    let head = Vector3::new(0.058, 0.05, 0.065) * hh * head_scale;
    let mut parts = vec![
        Shape::Ellipsoid {
            center: Point3::new(0.0, 0.0, hh - head.z),
            rot: Matrix3::identity(),
            radii: head,
        },
        Shape::Capsule {
            a: Point3::new(0.0, 0.0, 0.80 * hh),
            b: Point3::new(0.0, 0.0, hh - 1.6 * head.z),
            radius: 0.028 * hh * g,
        },
        Shape::Ellipsoid {
            center: Point3::new(0.0, 0.0, 0.68 * hh),
            rot: Matrix3::identity(),
            radii: Vector3::new(0.07 * g, 0.105 * g, 0.16) * hh,
        },
        Shape::Ellipsoid {
            center: Point3::new(0.0, 0.0, 0.545 * hh),
            rot: Matrix3::identity(),
            radii: Vector3::new(0.065 * g, 0.095 * g, 0.055) * hh,
        },
    ];
    let upper_r = 0.024 * hh * g;
    let fore_r = 0.02 * hh * g;
    for (side, arm) in [(1.0, h.joints.left_arm), (-1.0, h.joints.right_arm)] {
        let shoulder = Point3::new(0.0, side * (0.105 * g * hh + 0.6 * upper_r), 0.815 * hh);
        let elbow = shoulder + limb(arm.flexion, arm.abduction, side) * 0.18 * hh;
        let hand = elbow + limb(arm.flexion + arm.elbow, arm.abduction, side) * 0.24 * hh;
        parts.push(Shape::Capsule {
            a: shoulder,
            b: elbow,
            radius: upper_r,
        });
        parts.push(Shape::Capsule {
            a: elbow,
            b: hand,
            radius: fore_r,
        });
    }
    let foot = [0.15 * hh, 0.055 * hh * g, 0.04 * hh];
    for (side, leg) in [(1.0, h.joints.left_leg), (-1.0, h.joints.right_leg)] {
        let hip = Point3::new(0.0, side * 0.05 * g * hh, 0.52 * hh);
        let knee = hip + limb(leg.flexion, 0.0, side) * 0.245 * hh;
        let ankle = knee + limb(leg.flexion - leg.knee, 0.0, side) * 0.235 * hh;
        parts.push(Shape::Capsule {
            a: hip,
            b: knee,
            radius: 0.045 * hh * g,
        });
        parts.push(Shape::Capsule {
            a: knee,
            b: ankle,
            radius: 0.032 * hh * g,
        });
        parts.push(cuboid(
            [ankle.x + 0.3 * foot[0], ankle.y, ankle.z - foot[2] / 2.0],
            foot,
            Matrix3::identity(),
        ));
    }
    grounded(parts)
}

/// The parts lifted or lowered so that the lowest one touches z = 0 (a bent knee shortens a leg).
fn grounded(parts: Vec<Shape>) -> Vec<Shape> {
    let low = parts
        .iter()
        .filter_map(Shape::aabb)
        .map(|b| b.min.z)
        .fold(f64::INFINITY, f64::min);
    if !low.is_finite() {
        return parts;
    }
    let shift = Vector3::new(0.0, 0.0, -low);
    parts
        .iter()
        .map(|p| p.transformed(&Matrix3::identity(), &shift))
        .collect()
}

/// A slab `size` = [length, width, thickness] along its local axes whose edges are rounded to
/// half its thickness all round (the Minkowski sum of a rectangle and a ball: a core cuboid and
/// four capsules along its rim), like an upholstered cushion or a board with rounded edges.
/// `crown` = [top, bottom] bulges its faces outwards at the middle by that much (a padded
/// cushion's domed top), through a flat ellipsoid that meets the faces at the rounded rim.
fn rounded_slab(
    center: Point3<f64>,
    size: [f64; 3],
    rot: Matrix3<f64>,
    crown: [f64; 2],
) -> Vec<Shape> {
    let r = size[2] / 2.0;
    let (hx, hy) = (size[0] / 2.0 - r, size[1] / 2.0 - r);
    let at = |x: f64, y: f64, z: f64| center + rot * Vector3::new(x, y, z);
    let mut parts = vec![Shape::Cuboid {
        center,
        rot,
        half: Vector3::new(hx, hy, r),
    }];
    for (a, b) in [
        (at(-hx, -hy, 0.0), at(hx, -hy, 0.0)),
        (at(hx, -hy, 0.0), at(hx, hy, 0.0)),
        (at(hx, hy, 0.0), at(-hx, hy, 0.0)),
        (at(-hx, hy, 0.0), at(-hx, -hy, 0.0)),
    ] {
        parts.push(Shape::Capsule { a, b, radius: r });
    }
    let [top, bottom] = crown;
    if top > 0.0 || bottom > 0.0 {
        // Centred so that it reaches `top` above the upper face and `bottom` below the lower one;
        // at the rim (|x| = hx or |y| = hy) it lies inside the slab.
        parts.push(Shape::Ellipsoid {
            center: at(0.0, 0.0, (top - bottom) / 2.0),
            rot,
            radii: Vector3::new(hx, hy, r + (top + bottom) / 2.0),
        });
    }
    parts
}

/// A cylinder from `a` to `b` (a round leg, rung or tube).
fn rod(a: Point3<f64>, b: Point3<f64>, radius: f64) -> Shape {
    let axis = b - a;
    Shape::Cylinder {
        center: a + axis / 2.0,
        rot: frame_along(&axis),
        radius,
        half_height: axis.norm() / 2.0,
    }
}

/// A right-handed frame whose z axis is along `axis`.
fn frame_along(axis: &Vector3<f64>) -> Matrix3<f64> {
    let z = axis.normalize();
    let helper = if z.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let x = helper.cross(&z).normalize();
    let y = z.cross(&x);
    Matrix3::from_columns(&[x, y, z])
}

/// Thickness of the chair's seat (solid wood seats are 25–45 mm thick), its edges rounded.
const BOARD: f64 = 0.03;
/// Thickness of the chair's backrest (bent plywood or a steam-bent board, 15–20 mm).
const BACK_BOARD: f64 = 0.02;
/// Radius of the chair's round legs and back posts: 36 mm, a common size for the turned legs
/// of wooden dining and office chairs.
const LEG: f64 = 0.018;
/// Rake of the chair's back posts and backrest from vertical, degrees (a seat-to-back angle
/// of about 100°, as in most upright chairs).
const BACK_RAKE: f64 = 9.0;
/// Plan radius of the backrest's curve (curved round the sitter's back; bent-plywood backrests
/// are curved to about half a metre).
const BACK_CURVE: f64 = 0.5;

/// A wooden chair with a curved plywood backrest, as found in offices, seminar rooms and
/// kitchens: four round legs, two side rungs, two back posts raked
/// back, and a backrest shell curved in plan, on the upper 60 % of `back_height`, its ends on
/// the posts and its middle bowed out behind them; it faces +x. The seat board has rounded
/// edges.
fn chair(c: &Chair) -> Vec<Shape> {
    let (h, w, d, b) = (c.seat_height, c.seat_width, c.seat_depth, c.back_height);
    let (lx, ly) = (d / 2.0 - 0.03, w / 2.0 - 0.03);
    let under = h - BOARD;
    let mut parts = rounded_slab(
        Point3::new(0.0, 0.0, h - BOARD / 2.0),
        [d, w, BOARD],
        Matrix3::identity(),
        [0.0, 0.0],
    );
    for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
        parts.push(rod(
            Point3::new(sx * lx, sy * ly, 0.0),
            Point3::new(sx * lx, sy * ly, under),
            LEG,
        ));
    }
    // Side rungs between the front and back legs, 15 cm up.
    for sy in [1.0, -1.0] {
        parts.push(rod(
            Point3::new(lx, sy * ly, 0.15),
            Point3::new(-lx, sy * ly, 0.15),
            0.8 * LEG,
        ));
    }
    let rake = BACK_RAKE.to_radians();
    // The back posts rise from the rear legs' tops, leaning back, to the backrest's top.
    let up = Vector3::new(-rake.tan(), 0.0, 1.0);
    for sy in [1.0, -1.0] {
        let foot = Point3::new(-lx, sy * ly, under);
        parts.push(rod(foot, foot + up * (b + BOARD - LEG), LEG));
    }
    // The backrest: five panels on an arc, in a frame whose x is the seat's forward direction and
    // whose z is the posts' (raked) direction, bolted to the posts' front.
    let tilt = rotation(0.0, -rake, 0.0);
    let panel_h = 0.6 * b;
    let half_angle = ((w / 2.0) / BACK_CURVE).asin();
    let bow = BACK_CURVE * (1.0 - (ly / BACK_CURVE).asin().cos());
    let mid = Point3::new(-lx + LEG + BACK_BOARD / 2.0 - bow, 0.0, under) + up * (BOARD + 0.7 * b);
    let pieces = 5;
    for k in 0..pieces {
        let a = half_angle * (2.0 * (f64::from(k) + 0.5) / f64::from(pieces) - 1.0);
        // On the circle of radius BACK_CURVE whose centre is in front of the backrest.
        let local = Vector3::new(BACK_CURVE * (1.0 - a.cos()), BACK_CURVE * a.sin(), 0.0);
        let width = 2.0 * BACK_CURVE * (half_angle / f64::from(pieces)).sin() * 1.02;
        parts.push(cuboid(
            (mid + tilt * local).coords.into(),
            [BACK_BOARD, width, panel_h],
            tilt * rotation(-a, 0.0, 0.0),
        ));
    }
    parts
}

/// Seat cushion thickness of the office chair (moulded foam on a shell, 7–9 cm).
const CUSHION: f64 = 0.08;
/// Backrest cushion thickness.
const BACK_CUSHION: f64 = 0.07;
/// Armrest pad top above the seat: EN 1335-1 asks for 0.20–0.25 m on office work chairs.
const ARM_ABOVE_SEAT: f64 = 0.23;

/// An office swivel chair (seat and armrest heights within EN 1335-1's ranges for office work
/// chairs: seat height 0.40–0.51 m, armrests 0.20–0.25 m above the seat): a five-star base of tapered arms
/// sloping down to twin-wheel casters (50 mm), the hub and gas-lift column, the tilt mechanism
/// under the seat, a padded seat cushion with rounded edges and a domed top, a back bar from
/// under the seat and a padded backrest leaning back on it (rounded, its front bulging for
/// lumbar support), and two T-shaped armrests on brackets under the seat; it faces +x.
fn swivel_chair(c: &SwivelChair) -> Vec<Shape> {
    let caster = 0.025;
    let hub_bottom = 0.06;
    let hub_top = 0.13;
    let (h, w, d, b, r) = (
        c.seat_height,
        c.seat_width,
        c.seat_depth,
        c.back_height,
        c.base_radius,
    );
    let id = Matrix3::identity();
    let mut parts = Vec::with_capacity(40);
    for k in 0..5 {
        let a = (c.base_yaw + 72.0 * f64::from(k)).to_radians();
        let (s, co) = a.sin_cos();
        // A twin-wheel caster: a 50 mm wheel pair, its axle across the arm.
        parts.push(Shape::Cylinder {
            center: Point3::new(r * co, r * s, caster),
            rot: frame_along(&Vector3::new(-s, co, 0.0)),
            radius: caster,
            half_height: 0.02,
        });
        // The arm, thick at the hub and thinner at the caster's socket.
        parts.push(Shape::Capsule {
            a: Point3::new(0.04 * co, 0.04 * s, 0.105),
            b: Point3::new(r * co, r * s, 2.0 * caster + 0.015),
            radius: 0.018,
        });
        parts.push(Shape::Capsule {
            a: Point3::new(0.04 * co, 0.04 * s, 0.1),
            b: Point3::new(0.55 * r * co, 0.55 * r * s, 0.085),
            radius: 0.024,
        });
    }
    parts.push(upright_cylinder(
        [0.0, 0.0, (hub_bottom + hub_top) / 2.0],
        0.05,
        hub_top - hub_bottom,
    ));
    // The cushion's flat faces end `crown` below the seat's top, where its dome peaks.
    let crown = 0.015;
    let seat_bottom = h - crown - CUSHION;
    let mech_h = 0.05;
    let column_top = seat_bottom - mech_h;
    parts.push(upright_cylinder(
        [0.0, 0.0, (hub_top + column_top) / 2.0],
        0.028,
        column_top - hub_top,
    ));
    parts.push(cuboid(
        [0.0, 0.0, column_top + mech_h / 2.0],
        [0.26, 0.22, mech_h],
        id,
    ));
    parts.extend(rounded_slab(
        Point3::new(0.0, 0.0, seat_bottom + CUSHION / 2.0),
        [d, w, CUSHION],
        id,
        [crown, 0.0],
    ));
    // The backrest stands over the seat's rear edge, its lower edge `gap` above the seat, and
    // leans back by the tilt about that edge; the back bar runs from under the seat, behind
    // the backrest, up to its middle.
    let gap = 0.07;
    let tilt = c.back_tilt.to_radians();
    let lumbar = 0.02;
    let panel_h = b - gap - 0.03;
    let up = Vector3::new(-tilt.sin(), 0.0, tilt.cos());
    let front = Vector3::new(tilt.cos(), 0.0, tilt.sin());
    let foot = Point3::new(-d / 2.0, 0.0, h + gap);
    let centre = foot + up * (panel_h / 2.0) - front * (BACK_CUSHION / 2.0);
    // Local x down the backrest, y across, z forward (a right-handed frame).
    let frame = Matrix3::from_columns(&[-up, Vector3::y(), front]);
    parts.extend(rounded_slab(
        centre,
        [panel_h, 0.95 * w, BACK_CUSHION],
        frame,
        [lumbar, 0.005],
    ));
    let bar_x = -d / 2.0 - BACK_CUSHION - 0.01;
    let bar_top = h + gap + 0.2;
    parts.push(cuboid(
        [(bar_x - 0.015) / 2.0, 0.0, column_top + 0.015],
        [-bar_x + 0.015, 0.06, 0.03],
        id,
    ));
    parts.push(cuboid(
        [bar_x, 0.0, (column_top + bar_top) / 2.0],
        [0.03, 0.06, bar_top - column_top],
        id,
    ));
    // Armrests: a bracket out from under the seat, an upright over the seat's rear half, and a
    // rounded pad 0.25 m long whose rear end stops just short of the backrest.
    let pad_t = 0.035;
    let pad_x = -d / 2.0 + 0.01 + 0.125;
    let post_x = pad_x - 0.06;
    let pad_z = h + ARM_ABOVE_SEAT - pad_t / 2.0;
    for sy in [1.0, -1.0] {
        let y = sy * (w / 2.0 + 0.03);
        parts.push(cuboid(
            [post_x, sy * (w / 4.0 + 0.02), seat_bottom - 0.01],
            [0.05, w / 2.0 + 0.04, 0.02],
            id,
        ));
        parts.push(cuboid(
            [post_x, y, (seat_bottom + pad_z) / 2.0],
            [0.05, 0.02, pad_z - seat_bottom + 0.02],
            id,
        ));
        parts.extend(rounded_slab(
            Point3::new(pad_x, y, pad_z),
            [0.25, 0.075, pad_t],
            id,
            [0.0, 0.0],
        ));
    }
    parts
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::shape::Ray;

    fn top_and_bottom(parts: &[Shape]) -> (f64, f64) {
        let boxes: Vec<_> = parts.iter().filter_map(Shape::aabb).collect();
        let top = boxes
            .iter()
            .map(|b| b.max.z)
            .fold(f64::NEG_INFINITY, f64::max);
        let bottom = boxes.iter().map(|b| b.min.z).fold(f64::INFINITY, f64::min);
        (top, bottom)
    }

    #[test]
    fn humans_stand_on_the_floor_at_their_height() {
        for build in Build::ALL {
            let (height, girth) = build.dimensions();
            let h = Human {
                build,
                stance: Stance::Standing,
                height,
                girth,
                joints: Stance::Standing.joints(),
            };
            let parts = ShapeParams::Human(h).primitives(0.0);
            assert_eq!(parts.len(), 14);
            let (top, bottom) = top_and_bottom(&parts);
            assert!(bottom.abs() < 1e-12, "{build:?} bottom {bottom}");
            assert!((top - height).abs() < 0.02 * height, "{build:?} top {top}");
        }
    }

    #[test]
    fn raised_arms_reach_above_the_head_and_walking_stays_grounded() {
        let human = |stance: Stance| {
            ShapeParams::Human(Human {
                build: Build::Average,
                stance,
                height: 1.75,
                girth: 1.0,
                joints: stance.joints(),
            })
            .primitives(0.0)
        };
        let (top, _) = top_and_bottom(&human(Stance::ArmsRaised));
        assert!(top > 2.0, "hands at {top}");
        let (_, bottom) = top_and_bottom(&human(Stance::Walking));
        assert!(bottom.abs() < 1e-12);
        // The arm held out sideways reaches past the right shoulder by about an arm's length.
        let parts = human(Stance::ArmOut);
        let right = parts
            .iter()
            .filter_map(Shape::aabb)
            .map(|b| b.min.y)
            .fold(f64::INFINITY, f64::min);
        assert!(right < -0.8, "right hand at y = {right}");
    }

    /// The everyday stances keep the silhouette of a person standing: both feet on the floor,
    /// the hands below the shoulders and within a forearm of the body, feet at most a short
    /// step apart; each wide stance breaks at least one of these.
    #[test]
    fn everyday_stances_stay_upright_with_feet_down_and_hands_low() {
        let upright = |stance: Stance| {
            let h = Human {
                build: Build::Average,
                stance,
                height: 1.75,
                girth: 1.0,
                joints: stance.joints(),
            };
            let parts = ShapeParams::Human(h).primitives(0.0);
            let boxes: Vec<_> = parts.iter().filter_map(Shape::aabb).collect();
            // Parts 4..8 are the arms (upper, fore; left then right), 8..14 the legs with feet.
            let hands_low = [5, 7].iter().all(|&i| boxes[i].max.z < 0.815 * 1.75);
            let reach = boxes[4..8]
                .iter()
                .map(|b| b.max.x.max(-b.min.x).max(b.max.y.abs()).max(b.min.y.abs()))
                .fold(0.0, f64::max);
            let feet = [&boxes[10], &boxes[13]];
            let feet_down = feet.iter().all(|b| b.min.z < 0.02);
            let step = (feet[0].min.x - feet[1].min.x).abs();
            hands_low && reach < 0.5 && feet_down && step < 0.3
        };
        for stance in Stance::EVERYDAY {
            assert!(upright(stance), "{stance:?}");
        }
        for stance in Stance::ALL {
            if !Stance::EVERYDAY.contains(&stance) {
                assert!(!upright(stance), "{stance:?}");
            }
        }
    }

    /// The nearest hit of a ray from `o` along `d` on any part: distance and normal.
    fn cast(parts: &[Shape], o: [f64; 3], d: [f64; 3]) -> Option<(f64, Vector3<f64>)> {
        let ray = Ray::new(Point3::from(o), Vector3::from(d));
        parts
            .iter()
            .filter_map(|p| p.intersect(&ray, 0.0, f64::INFINITY))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// Height of the first surface met by a ray straight down from 3 m at (x, y).
    fn drop_at(parts: &[Shape], x: f64, y: f64) -> Option<f64> {
        cast(parts, [x, y, 3.0], [0.0, 0.0, -1.0]).map(|(t, _)| 3.0 - t)
    }

    #[test]
    fn rounded_slab_has_round_edges_and_a_domed_top() {
        let parts = rounded_slab(
            Point3::new(0.0, 0.0, 0.5),
            [0.4, 0.3, 0.08],
            Matrix3::identity(),
            [0.02, 0.0],
        );
        assert_eq!(parts.len(), 6);
        let (top, bottom) = top_and_bottom(&parts);
        assert!((top - 0.56).abs() < 1e-12 && (bottom - 0.46).abs() < 1e-12);
        // The dome peaks in the middle and falls to the flat face towards the rim.
        assert!((drop_at(&parts, 0.0, 0.0).unwrap() - 0.56).abs() < 1e-9);
        let part_way = drop_at(&parts, 0.1, 0.0).unwrap();
        assert!(part_way > 0.545 && part_way < 0.555, "{part_way}");
        assert!((drop_at(&parts, 0.155, 0.0).unwrap() - 0.54).abs() < 1e-9);
        // Past the flat face the edge rounds off like a ball of the slab's half thickness...
        let edge = drop_at(&parts, 0.19, 0.0).unwrap();
        let want = 0.5 + (0.04f64.powi(2) - 0.03f64.powi(2)).sqrt();
        assert!((edge - want).abs() < 1e-9, "{edge} {want}");
        // ...and so do the corners in plan: a cuboid's corner would be hit here.
        assert!(drop_at(&parts, 0.195, 0.145).is_none());
        // A ray at mid-height meets the rim square on.
        let (t, n) = cast(&parts, [1.0, 0.0, 0.5], [-1.0, 0.0, 0.0]).unwrap();
        assert!((t - 0.8).abs() < 1e-9 && (n - Vector3::x()).norm() < 1e-9);
    }

    #[test]
    fn chairs_have_their_parts_at_their_heights() {
        let c = Chair {
            seat_height: 0.45,
            seat_width: 0.42,
            seat_depth: 0.42,
            back_height: 0.45,
        };
        let parts = ShapeParams::Chair(c).primitives(0.0);
        // Seat board (5), four legs, two rungs, two back posts, five backrest panels.
        assert_eq!(parts.len(), 18);
        let (top, bottom) = top_and_bottom(&parts);
        assert!(bottom.abs() < 1e-12, "bottom {bottom}");
        assert!((0.88..0.92).contains(&top), "backrest top {top}");
        assert!((drop_at(&parts, 0.0, 0.0).unwrap() - 0.45).abs() < 1e-9);
        // Round legs: a level ray across the front legs meets one with a level normal that
        // turns with where it strikes.
        let (lx, ly) = (0.21 - 0.03, 0.21 - 0.03);
        let (_, n) = cast(&parts, [lx + 0.009, 2.0, 0.3], [0.0, -1.0, 0.0]).unwrap();
        assert!(n.z.abs() < 1e-9 && n.x > 0.3, "leg normal {n:?}");
        assert!(cast(&parts, [lx + 0.025, 2.0, 0.3], [0.0, -1.0, 0.0]).is_none());
        // The backrest, seen from behind at its middle height, bows out behind the posts: its
        // middle is met before its sides, by as much as the curve's sagitta.
        let from_behind = |y: f64| cast(&parts, [-2.0, y, 0.45 + 0.7 * 0.45], [1.0, 0.0, 0.0]);
        let (t_mid, n_mid) = from_behind(0.0).unwrap();
        let (t_side, _) = from_behind(0.75 * ly).unwrap();
        let bow = 0.5 * (1.0 - (0.75 * ly / 0.5f64).asin().cos());
        assert!(
            (t_side - t_mid - bow).abs() < 0.003,
            "bow {}",
            t_side - t_mid
        );
        assert!(n_mid.x < -0.95 && n_mid.z < -0.1, "raked back: {n_mid:?}");
        // Backrest panels and posts meet: no ray passes between them at the posts' line.
        assert!(
            cast(
                &parts,
                [-2.0, ly - 0.013, 0.45 + 0.7 * 0.45],
                [1.0, 0.0, 0.0]
            )
            .is_some()
        );

        let s = SwivelChair {
            seat_height: 0.47,
            seat_width: 0.48,
            seat_depth: 0.46,
            back_height: 0.55,
            base_radius: 0.32,
            base_yaw: 0.0,
            back_tilt: 10.0,
        };
        let parts = ShapeParams::SwivelChair(s).primitives(0.0);
        // Base 5 × (caster, two arm pieces), hub, column, mechanism, cushion 6, two bars,
        // backrest 6, two armrests of 7.
        assert_eq!(parts.len(), 46);
        let (top, bottom) = top_and_bottom(&parts);
        assert!(bottom.abs() < 1e-12, "bottom {bottom}");
        assert!((0.95..1.05).contains(&top), "backrest top {top}");
        // The cushion's dome peaks at the seat height; its edge is rounded below it.
        assert!((drop_at(&parts, 0.0, 0.0).unwrap() - 0.47).abs() < 1e-9);
        let edge = drop_at(&parts, 0.225, 0.0).unwrap();
        assert!(edge < 0.44, "seat edge at {edge}");
        // Armrest pads 0.23 m above the seat, beside it.
        let arm = drop_at(&parts, -0.1, 0.27).unwrap();
        assert!((arm - 0.70).abs() < 1e-9, "armrest at {arm}");
        // The backrest's front bulges (lumbar pad) and is curved: the normal of its front
        // tilts up at its top and down at its bottom.
        let back_front = |z: f64| cast(&parts, [2.0, 0.0, z], [-1.0, 0.0, 0.0]).unwrap().1;
        let (low, high) = (back_front(0.64), back_front(0.93));
        assert!(low.z < high.z, "front normals {low:?} {high:?}");
        // Casters are wheels on the floor: a level ray low down meets the first one's rim.
        let (t, n) = cast(&parts, [2.0, 0.01, 0.01], [-1.0, 0.0, 0.0]).unwrap();
        assert!((t - (2.0 - 0.34)).abs() < 1e-9, "caster rim at {}", 2.0 - t);
        assert!(n.x > 0.7 && n.z < -0.5 && n.y.abs() < 1e-9, "{n:?}");
    }

    #[test]
    fn a_tethered_ball_reaches_the_floor() {
        let parts = ShapeParams::Sphere {
            radius: 0.15,
            tether: true,
        }
        .primitives(0.8);
        assert_eq!(parts.len(), 2);
        let (top, bottom) = top_and_bottom(&parts);
        assert!((bottom + 0.8).abs() < 1e-12 && (top - 0.3).abs() < 1e-12);
    }
}
