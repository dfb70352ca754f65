use crate::{ffi, Model, NGROUP};
use std::ptr::NonNull;

/// Simulation state (`mjData`) of one model, freed on drop.
///
/// Every method takes the [`Model`] the data was made from; passing another
/// model is a programming error caught by an assertion (MuJoCo would read
/// out of bounds). The data remembers its model's identity
/// ([`Model::identity`]), not its address, so a model dropped and another
/// allocated at the same address is caught too.
pub struct Data {
    ptr: NonNull<ffi::mjData>,
    model_id: u64,
    nq: usize,
    nv: usize,
    nu: usize,
    nbody: usize,
    ngeom: usize,
}

// SAFETY: mjData owns its buffers and has no thread affinity; it is not
// Sync because nearly every MuJoCo call writes to it.
unsafe impl Send for Data {}

/// The nearest hit of a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    pub dist: f64,
    pub geom: usize,
}

/// One active contact, as MuJoCo reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    pub geom1: usize,
    pub geom2: usize,
    /// Signed distance (negative = penetration), m.
    pub dist: f64,
    pub pos: [f64; 3],
    /// Contact normal (first row of the contact frame), from geom1 to geom2.
    pub normal: [f64; 3],
    /// Contact frame, row-major: normal, then two tangents.
    pub frame: [f64; 9],
    /// The friction MuJoCo applies (tangent 1, tangent 2, spin, roll 1,
    /// roll 2): a contact pair's own, else the geoms' combined.
    pub friction: [f64; 5],
    index: usize,
}

/// MuJoCo raises an error (which ends the process, see `log`) on a ray
/// direction shorter than `mjMINVAL`, or one that is not a number: refused
/// here as a panic naming the call, like every other input it would reject.
fn check_direction(call: &str, dir: &[f64]) {
    let norm = dir.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(
        norm.is_finite() && norm >= ffi::mjMINVAL,
        "{call}: direction {dir:?} has length {norm}, not a usable ray direction"
    );
}

fn group_mask(groups: Option<&[bool; NGROUP]>) -> Option<[u8; NGROUP]> {
    groups.map(|g| g.map(u8::from))
}

impl Data {
    pub fn new(model: &Model) -> Self {
        // SAFETY: valid model; mj_makeData aborts only on out-of-memory.
        let ptr = unsafe { ffi::mj_makeData(model.as_ptr()) };
        let ptr = NonNull::new(ptr).expect("mj_makeData returned NULL (out of memory)");
        Data {
            ptr,
            model_id: model.identity(),
            nq: model.nq(),
            nv: model.nv(),
            nu: model.nu(),
            nbody: model.nbody(),
            ngeom: model.ngeom(),
        }
    }

    #[inline]
    fn check(&self, model: &Model) {
        assert!(
            self.model_id == model.identity(),
            "lpnav-mujoco: Data used with a Model it was not made from (made from model #{}, given model #{})",
            self.model_id,
            model.identity()
        );
    }

    /// The identity of the model this data was made from.
    pub fn model_identity(&self) -> u64 {
        self.model_id
    }

    pub fn raw(&self) -> &ffi::mjData {
        // SAFETY: valid for the lifetime of self.
        unsafe { self.ptr.as_ref() }
    }

    /// The C struct, for writing state in place.
    ///
    /// # Safety
    /// The safe accessors trust the struct's array pointers, its arena and
    /// stack bookkeeping and `ncon`; the caller must change none of them,
    /// only values of the state arrays.
    pub unsafe fn raw_mut(&mut self) -> &mut ffi::mjData {
        // SAFETY: exclusive borrow; the caller keeps the invariants above.
        unsafe { self.ptr.as_mut() }
    }

    pub fn step(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: matching model and data.
        unsafe { ffi::mj_step(model.as_ptr(), self.ptr.as_ptr()) }
    }
    pub fn forward(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: matching model and data.
        unsafe { ffi::mj_forward(model.as_ptr(), self.ptr.as_ptr()) }
    }
    /// Positions-only pipeline (body poses, geom poses): enough for rays.
    pub fn kinematics(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: matching model and data.
        unsafe { ffi::mj_kinematics(model.as_ptr(), self.ptr.as_ptr()) }
    }
    pub fn reset(&mut self, model: &Model) {
        self.check(model);
        // SAFETY: matching model and data.
        unsafe { ffi::mj_resetData(model.as_ptr(), self.ptr.as_ptr()) }
    }
    /// Resets to keyframe `key`; panics if the model has no such keyframe.
    pub fn reset_keyframe(&mut self, model: &Model, key: usize) {
        self.check(model);
        assert!(key < model.nkey(), "keyframe {key} out of range ({} keyframes)", model.nkey());
        // SAFETY: matching model and data, key in range.
        unsafe { ffi::mj_resetDataKeyframe(model.as_ptr(), self.ptr.as_ptr(), key as i32) }
    }

    pub fn time(&self) -> f64 {
        self.raw().time
    }

    fn slice(&self, p: *mut f64, n: usize) -> &[f64] {
        // SAFETY: MuJoCo allocates these arrays with the sizes recorded at construction.
        unsafe { std::slice::from_raw_parts(p, n) }
    }
    fn slice_mut(&mut self, p: *mut f64, n: usize) -> &mut [f64] {
        // SAFETY: as above, exclusive borrow.
        unsafe { std::slice::from_raw_parts_mut(p, n) }
    }

    pub fn qpos(&self) -> &[f64] {
        self.slice(self.raw().qpos, self.nq)
    }
    pub fn qpos_mut(&mut self) -> &mut [f64] {
        let (p, n) = (self.raw().qpos, self.nq);
        self.slice_mut(p, n)
    }
    pub fn qvel(&self) -> &[f64] {
        self.slice(self.raw().qvel, self.nv)
    }
    pub fn qvel_mut(&mut self) -> &mut [f64] {
        let (p, n) = (self.raw().qvel, self.nv);
        self.slice_mut(p, n)
    }
    pub fn qacc(&self) -> &[f64] {
        self.slice(self.raw().qacc, self.nv)
    }
    pub fn ctrl(&self) -> &[f64] {
        self.slice(self.raw().ctrl, self.nu)
    }
    pub fn ctrl_mut(&mut self) -> &mut [f64] {
        let (p, n) = (self.raw().ctrl, self.nu);
        self.slice_mut(p, n)
    }
    pub fn qfrc_applied_mut(&mut self) -> &mut [f64] {
        let (p, n) = (self.raw().qfrc_applied, self.nv);
        self.slice_mut(p, n)
    }
    pub fn actuator_force(&self) -> &[f64] {
        self.slice(self.raw().actuator_force, self.nu)
    }
    /// Sets the pose of mocap body `body` (position, yaw-only or full
    /// quaternion w, x, y, z); takes effect at the next forward/step.
    /// Panics if `body` is not a mocap body.
    pub fn set_mocap_pose(&mut self, model: &Model, body: usize, pos: [f64; 3], quat: [f64; 4]) {
        self.check(model);
        let id = model.body_mocapid()[body];
        assert!(id >= 0, "body {body} is not a mocap body");
        let n = model.raw().nmocap as usize;
        let id = id as usize;
        let (p, q) = (self.raw().mocap_pos, self.raw().mocap_quat);
        self.slice_mut(p, 3 * n)[3 * id..3 * id + 3].copy_from_slice(&pos);
        self.slice_mut(q, 4 * n)[4 * id..4 * id + 4].copy_from_slice(&quat);
    }

    /// World position of body `b`.
    pub fn xpos(&self, b: usize) -> [f64; 3] {
        let s = &self.slice(self.raw().xpos, 3 * self.nbody)[3 * b..3 * b + 3];
        [s[0], s[1], s[2]]
    }
    /// World orientation (w, x, y, z) of body `b`.
    pub fn xquat(&self, b: usize) -> [f64; 4] {
        let s = &self.slice(self.raw().xquat, 4 * self.nbody)[4 * b..4 * b + 4];
        [s[0], s[1], s[2], s[3]]
    }
    /// World rotation matrix (row-major) of body `b`.
    pub fn xmat(&self, b: usize) -> [f64; 9] {
        let s = &self.slice(self.raw().xmat, 9 * self.nbody)[9 * b..9 * b + 9];
        let mut out = [0.0; 9];
        out.copy_from_slice(s);
        out
    }
    /// World position of geom `g`.
    pub fn geom_xpos(&self, g: usize) -> [f64; 3] {
        let s = &self.slice(self.raw().geom_xpos, 3 * self.ngeom)[3 * g..3 * g + 3];
        [s[0], s[1], s[2]]
    }
    /// Velocity of body `b` (angular then linear, 6 values), in the body's
    /// local frame when `local`, else world-oriented. Panics if `b` is not a
    /// body of the model (MuJoCo would index its arrays with it unchecked).
    pub fn body_velocity(&self, model: &Model, b: usize, local: bool) -> [f64; 6] {
        self.check(model);
        assert!(b < self.nbody, "body_velocity: body {b} out of range ({} bodies)", self.nbody);
        let mut res = [0.0; 6];
        // SAFETY: matching model/data, 6-element output.
        unsafe {
            ffi::mj_objectVelocity(
                model.as_ptr(),
                self.ptr.as_ptr(),
                ffi::mjtObj_mjOBJ_BODY as i32,
                b as i32,
                res.as_mut_ptr(),
                local as i32,
            )
        };
        res
    }

    /// Active contacts after the last step/forward.
    pub fn contacts(&self) -> impl Iterator<Item = Contact> + '_ {
        let d = self.raw();
        let n = d.ncon.max(0) as usize;
        // SAFETY: d->contact holds ncon entries.
        let cs: &[ffi::mjContact] = if n == 0 { &[] } else { unsafe { std::slice::from_raw_parts(d.contact, n) } };
        cs.iter().enumerate().map(|(index, c)| Contact {
            geom1: c.geom1.max(0) as usize,
            geom2: c.geom2.max(0) as usize,
            dist: c.dist,
            pos: c.pos,
            normal: [c.frame[0], c.frame[1], c.frame[2]],
            frame: c.frame,
            friction: c.friction,
            index,
        })
    }

    /// Contact force of `contact` in its contact frame (normal first).
    /// Panics if `contact` is not among this data's current contacts (one
    /// kept from before a step that left fewer).
    pub fn contact_force(&self, model: &Model, contact: &Contact) -> [f64; 6] {
        self.check(model);
        let ncon = self.raw().ncon.max(0) as usize;
        assert!(contact.index < ncon, "contact_force: contact {} out of range ({ncon} contacts now)", contact.index);
        let mut res = [0.0; 6];
        // SAFETY: index within ncon of this data.
        unsafe { ffi::mj_contactForce(model.as_ptr(), self.ptr.as_ptr(), contact.index as i32, res.as_mut_ptr()) };
        res
    }

    /// Casts one ray from `pnt` along `dir` (need not be unit: the distance is
    /// in units of `|dir|`). `groups` selects geom groups (None = all);
    /// `include_static` includes geoms of the world body; `exclude_body`
    /// skips one body (-1 = none). Returns None on a miss.
    pub fn ray(
        &self,
        model: &Model,
        pnt: [f64; 3],
        dir: [f64; 3],
        groups: Option<&[bool; NGROUP]>,
        include_static: bool,
        exclude_body: i32,
    ) -> Option<RayHit> {
        self.check(model);
        check_direction("ray", &dir);
        let mask = group_mask(groups);
        let mut geom = -1i32;
        // SAFETY: valid inputs; normal output may be NULL.
        let dist = unsafe {
            ffi::mj_ray(
                model.as_ptr(),
                self.ptr.as_ptr(),
                pnt.as_ptr(),
                dir.as_ptr(),
                mask.as_ref().map_or(std::ptr::null(), |m| m.as_ptr()),
                include_static,
                exclude_body,
                &mut geom,
                std::ptr::null_mut(),
            )
        };
        (dist >= 0.0 && geom >= 0).then_some(RayHit { dist, geom: geom as usize })
    }

    /// Intersects one ray with one geom (MuJoCo's `mju_rayGeom` on the geom's
    /// current pose): the distance in units of `|dir|`, or None on a miss.
    /// Cheaper than [`ray`](Self::ray) when the candidate geoms are known.
    pub fn ray_geom(&self, model: &Model, geom: usize, pnt: [f64; 3], dir: [f64; 3]) -> Option<f64> {
        self.check(model);
        let d = self.raw();
        let n = self.ngeom;
        assert!(geom < n, "geom {geom} out of range ({n} geoms)");
        // SAFETY: geom_xpos/xmat hold 3/9 values per geom; model arrays 3 per geom.
        let dist = unsafe {
            ffi::mju_rayGeom(
                d.geom_xpos.add(3 * geom),
                d.geom_xmat.add(9 * geom),
                model.geom_size().as_ptr().add(3 * geom),
                pnt.as_ptr(),
                dir.as_ptr(),
                model.geom_type()[geom],
                std::ptr::null_mut(),
            )
        };
        (dist >= 0.0).then_some(dist)
    }

    /// Casts `dirs.len() / 3` rays from one point. Writes the distance of each
    /// into `dist` (-1 for no hit within `cutoff`) and the geom id into `geom`
    /// (-1 for none). MuJoCo's cutoff does not prune infinite planes (a floor
    /// hit at 26 m comes back with a 4 m cutoff), so hits beyond `cutoff` are
    /// turned into misses here.
    #[allow(clippy::too_many_arguments)]
    pub fn multi_ray(
        &mut self,
        model: &Model,
        pnt: [f64; 3],
        dirs: &[f64],
        groups: Option<&[bool; NGROUP]>,
        include_static: bool,
        exclude_body: i32,
        cutoff: f64,
        dist: &mut [f64],
        geom: &mut [i32],
    ) {
        self.check(model);
        let n = dirs.len() / 3;
        assert!(dirs.len() == 3 * n && dist.len() >= n && geom.len() >= n, "multi_ray: buffer sizes disagree");
        for dir in dirs.chunks_exact(3) {
            check_direction("multi_ray", dir);
        }
        let mask = group_mask(groups);
        // SAFETY: buffers sized for n rays; normal output NULL.
        unsafe {
            ffi::mj_multiRay(
                model.as_ptr(),
                self.ptr.as_ptr(),
                pnt.as_ptr(),
                dirs.as_ptr(),
                mask.as_ref().map_or(std::ptr::null(), |m| m.as_ptr()),
                include_static,
                exclude_body,
                geom.as_mut_ptr(),
                dist.as_mut_ptr(),
                std::ptr::null_mut(),
                n as i32,
                cutoff,
            )
        };
        for i in 0..n {
            if dist[i] < 0.0 || dist[i] > cutoff || geom[i] < 0 {
                dist[i] = -1.0;
                geom[i] = -1;
            }
        }
    }

    /// How often each MuJoCo warning fired since the last reset (index by
    /// `ffi::mjtWarning_*`); a nonzero `BADQACC` means the simulation diverged.
    pub fn warning_counts(&self) -> [i32; ffi::mjtWarning_mjNWARNING as usize] {
        self.raw().warning.map(|w| w.number)
    }

    /// True when the state holds NaN/inf or MuJoCo flagged divergence.
    pub fn diverged(&self) -> bool {
        self.raw().warning[ffi::mjtWarning_mjWARN_BADQACC as usize].number > 0
            || self.qpos().iter().chain(self.qvel()).any(|v| !v.is_finite())
    }

    /// MuJoCo's internal timers (total seconds, call count) by `ffi::mjtTimer_*`.
    pub fn timers(&self) -> [(f64, i32); ffi::mjtTimer_mjNTIMER as usize] {
        self.raw().timer.map(|t| (t.duration, t.number))
    }
}

impl Drop for Data {
    fn drop(&mut self) {
        // SAFETY: we own the data.
        unsafe { ffi::mj_deleteData(self.ptr.as_ptr()) }
    }
}
