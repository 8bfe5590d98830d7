//! Route guidance: the way through the crowd that the governed robot can drive, as a point to head
//! for.
//!
//! The policy observes the goal as a distance and a bearing. Heading straight for the goal, a
//! governed robot wedges itself into gaps the safety governor will not let it through, and waits
//! there while a wider way round existed (issue 19's failure analysis: passable timeouts ended
//! 0.55 m from someone). A [`Route`] finds the cheapest way to the goal whose every point keeps
//! `clearance_m` from every person's centre (the governor's field radius plus a body, so the
//! governor lets it pass) and the robot's disc inside the walls, a cell costing its length plus a
//! comfort cost that falls from `comfort_steps` cells at the clearance to none `comfort_m` beyond
//! it (the inflation of a navigation costmap: a roomier gap wins unless much longer), and returns the point
//! `lookahead_m` along it: the observation's bearing points there instead of at the goal (its
//! distance stays the goal's).
//!
//! With `ospace_steps` above zero the route is group-aware: a cell inside a group's o-space
//! ([`sang_perception::group_space::in_ospace`], the region the evaluation counts as a breach)
//! costs that many straight cell steps more, so the route goes round a conversation where the
//! way round is not much longer and crosses it only where no other way is near (a soft cost, as
//! the social layers of a navigation costmap; the governor alone decides what is safe). Only
//! while a way keeps the full clearance: where the fallback had to lower it, heading for the
//! widest gap regardless of groups reached the goal more often (issue 19, docs/navigation.md).
//!
//! Where no such way leads from the robot, the clearance is lowered in steps of
//! `fallback_step_m` down to `fallback_min_m` and the first clearance at which a way exists is
//! planned: the robot heads for the widest gap there is (within a step), where people have the most
//! room to step aside, instead of pressing straight at the goal through whoever stands in line.
//! The governor still keeps its clearance, so the robot waits there until people make way. Below
//! the lowest step (or with the fallback off) the bearing is the goal's, as without a route.
//!
//! The cost-to-goal field is rebuilt every `replan_steps` steps (people move slowly; the point to
//! head for follows the robot every step) by Dijkstra's algorithm on a grid of `cell_m` cells with
//! octile step costs 5 and 7 (7/5 approximates the diagonal's sqrt 2 within 1 %). Written here
//! rather than taken from a path-finding crate because those allocate per search; this one owns a
//! fixed-capacity grid and heap built once, so replanning and stepping allocate nothing, and the
//! same bits come out for the same inputs. A hall with more cells than [`ROUTE_CELLS`] is searched
//! on coarser cells.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use sang_perception::group_space::{for_each_group, in_ospace, ospace_bounds};
use sang_perception::{Grouping, Person};

use crate::map::KnownMap;

/// Capacity of the route grid, cells: a 12.8 x 12.8 m hall at 0.05 m.
pub const ROUTE_CELLS: usize = 1 << 16;

const STRAIGHT: u32 = 5;
const DIAGONAL: u32 = 7;
const UNREACHED: u32 = u32::MAX;
/// The eight grid neighbours, straight ones first (the fixed order keeps the walk deterministic).
const NEIGHBOURS: [(isize, isize); 8] =
    [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)];

/// One step from a grid cell to a neighbour: the search, the widest-way pass and the walk along the
/// route all step the same way.
#[derive(Debug, Clone, Copy)]
struct Step {
    to: usize,
    /// Octile cost of the step.
    cost: u32,
    /// The least room the step passes: the neighbour's and, for a diagonal, both side cells' (no
    /// corner cutting).
    room: f32,
}

/// The steps from cell `i` of a `cols x rows` grid whose cells have `room`, in [`NEIGHBOURS`] order.
fn steps(room: &[f32], cols: usize, rows: usize, i: usize) -> impl Iterator<Item = Step> + '_ {
    let (ic, ir) = ((i % cols) as isize, (i / cols) as isize);
    let cell = move |c: isize, r: isize| r as usize * cols + c as usize;
    NEIGHBOURS.into_iter().filter_map(move |(dc, dr)| {
        let (nc, nr) = (ic + dc, ir + dr);
        if nc < 0 || nr < 0 || nc >= cols as isize || nr >= rows as isize {
            return None;
        }
        let to = cell(nc, nr);
        Some(if dc != 0 && dr != 0 {
            Step { to, cost: DIAGONAL, room: room[to].min(room[cell(nc, ir)]).min(room[cell(ic, nr)]) }
        } else {
            Step { to, cost: STRAIGHT, room: room[to] }
        })
    })
}

/// The cells of a `cols x rows` grid within `span` cells (in x and in y) of cell `i`, each with its
/// distance from `i` in cells along x and y.
fn around(cols: usize, rows: usize, i: usize, span: isize) -> impl Iterator<Item = (usize, u64, u64)> {
    let (ic, ir) = ((i % cols) as isize, (i / cols) as isize);
    let columns = (ic - span).max(0)..(ic + span + 1).min(cols as isize);
    ((ir - span).max(0)..(ir + span + 1).min(rows as isize)).flat_map(move |r| {
        columns.clone().map(move |c| {
            (r as usize * cols + c as usize, (c - ic).unsigned_abs() as u64, (r - ir).unsigned_abs() as u64)
        })
    })
}

/// How the route is planned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteConfig {
    /// Centre distance from every person that the route keeps, metres.
    pub clearance_m: f32,
    /// The robot's radius: its disc stays inside the walls, metres.
    pub robot_radius_m: f32,
    /// How far along the route the point to head for lies, metres.
    pub lookahead_m: f32,
    /// The route is replanned every this many steps (and at a reset).
    pub replan_steps: u32,
    /// Grid cell, metres (coarsened when the hall does not fit [`ROUTE_CELLS`]).
    pub cell_m: f32,
    /// Beyond the clearance, up to this much farther from a person, a cell costs extra (most at
    /// the clearance, none at its end), so that of two ways the route takes the roomier one
    /// unless the other is much shorter, metres; 0 for the shortest way.
    pub comfort_m: f32,
    /// The most extra cost of a cell next to the clearance, in straight cell steps.
    pub comfort_steps: f32,
    /// Extra cost of a cell inside a group's o-space, in straight cell steps; 0: the route
    /// ignores groups.
    pub ospace_steps: f32,
    /// Where no way keeps `clearance_m`, the clearance is lowered by this much at a time, metres;
    /// 0 turns the fallback off.
    pub fallback_step_m: f32,
    /// The lowest clearance the fallback tries, metres.
    pub fallback_min_m: f32,
    /// Where no way keeps `clearance_m` (the fallback's plan), a robot that has stood or turned
    /// inside a group's o-space for this many steps without coming [`LINGER_PROGRESS_M`] closer
    /// to the goal heads out of it, for the nearest place outside every o-space, and plans
    /// afresh from there; 0: it stays on the fallback's way.
    pub linger_steps: u32,
}

/// How much closer to the goal a robot inside an o-space must come to count as passing through
/// it rather than lingering there ([`RouteConfig::linger_steps`]), metres.
pub const LINGER_PROGRESS_M: f32 = 0.1;

impl RouteConfig {
    /// The route a governed robot of `robot_radius_m` can drive: the shortest way keeping
    /// `clearance_m` from everyone, heading 1 m ahead, replanned every second on 5 cm cells.
    pub fn governed(clearance_m: f32, robot_radius_m: f32) -> Self {
        Self {
            clearance_m,
            robot_radius_m,
            lookahead_m: 1.0,
            replan_steps: 10,
            cell_m: 0.05,
            // The shortest way. Measured with the shipped policies (issue 19,
            // docs/navigation.md): 0.3 m at 0.5 steps keeps the closest approach where the
            // passage allows 0.60-0.61 m on synthetic CPP seeds 0-2 (0.599 m on seed 2 without)
            // with success within noise in `sang eval nav`, and no touch on the thesis protocol
            // since people stopped stepping into a standing robot; but `sang run` with camera
            // people reached 44 of 50 goals on synthetic-cpp with it, 47 without. 1 or 2 steps
            // breached more o-spaces (the margin makes a group's empty middle cheap); 2 steps
            // cost synthetic CPP success (90.9 %), as 5 steps or 0.5 m did before.
            comfort_m: 0.0,
            comfort_steps: 0.0,
            ospace_steps: 0.0,
            fallback_step_m: 0.04,
            fallback_min_m: 0.30,
            linger_steps: 0,
        }
    }

    pub fn validate(&self) -> Result<(), RouteError> {
        let pos = |v: f32| v.is_finite() && v > 0.0;
        let radius_ok = self.robot_radius_m.is_finite() && self.robot_radius_m >= 0.0;
        let sizes_ok = pos(self.clearance_m) && pos(self.lookahead_m) && pos(self.cell_m);
        let comfort_ok = [self.comfort_m, self.comfort_steps, self.ospace_steps]
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0)
            && self.comfort_steps <= 1000.0
            && self.ospace_steps <= 1000.0;
        // A step of at least a millimetre bounds the searches per replan.
        let fallback_ok = (self.fallback_step_m == 0.0 || self.fallback_step_m >= 1e-3)
            && self.fallback_step_m.is_finite()
            && self.fallback_min_m.is_finite()
            && self.fallback_min_m >= 0.0
            && (self.fallback_step_m == 0.0 || self.fallback_min_m <= self.clearance_m);
        if !(sizes_ok && radius_ok && comfort_ok && fallback_ok && self.replan_steps > 0) {
            return Err(RouteError(*self));
        }
        Ok(())
    }
}

/// Route parameters out of range (see [`RouteConfig::validate`]).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("route parameters out of range: {0:?}")]
pub struct RouteError(pub RouteConfig);

/// A route planner with its grid (see the module documentation).
#[derive(Debug, Clone)]
pub struct Route {
    cfg: RouteConfig,
    /// Grid origin (the hall's lower corner), cell size and shape of the current plan.
    x0: f32,
    y0: f32,
    cell: f32,
    cols: usize,
    rows: usize,
    /// Distance from the cell's centre to the nearest person (infinite beyond the clearance and
    /// comfort margin of everyone), negative infinity where the robot's disc meets a wall.
    room: Box<[f32]>,
    /// Cost to the goal in octile units, `UNREACHED` where no route leads.
    cost: Box<[u32]>,
    /// The fallback's field: the largest clearance at which the cell is reached from the goal.
    widest: Box<[f32]>,
    /// The cell's centre lies in some group's o-space.
    in_group: Box<[bool]>,
    heap: BinaryHeap<Reverse<(u32, u32)>>,
    goal: [f32; 2],
    /// The clearance the current plan keeps (lower than configured after a fallback).
    clearance: f32,
    planned: bool,
    /// Steps the robot has been inside an o-space without coming closer to the goal, and its
    /// distance to the goal when it last did ([`RouteConfig::linger_steps`]).
    lingered: u32,
    best_goal_m: f32,
    /// The robot is heading out of an o-space; `cost` then holds the way out
    /// ([`Route::search_exit`]) until the next plan.
    leaving: bool,
    exit_field: bool,
}

impl Route {
    /// A planner; its buffers are allocated here, once.
    pub fn new(cfg: RouteConfig) -> Result<Self, RouteError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            x0: 0.0,
            y0: 0.0,
            cell: cfg.cell_m,
            cols: 0,
            rows: 0,
            room: vec![f32::NEG_INFINITY; ROUTE_CELLS].into_boxed_slice(),
            cost: vec![UNREACHED; ROUTE_CELLS].into_boxed_slice(),
            widest: vec![f32::NEG_INFINITY; ROUTE_CELLS].into_boxed_slice(),
            in_group: vec![false; ROUTE_CELLS].into_boxed_slice(),
            // Lazy deletion pushes a cell once per improvement: at most 8 per cell, in practice
            // well under 2. A full heap ends the search early (cells left unreached), it never grows.
            heap: BinaryHeap::with_capacity(2 * ROUTE_CELLS),
            goal: [0.0; 2],
            clearance: cfg.clearance_m,
            planned: false,
            lingered: 0,
            best_goal_m: f32::INFINITY,
            leaving: false,
            exit_field: false,
        })
    }

    pub fn config(&self) -> &RouteConfig {
        &self.cfg
    }

    /// The clearance the current plan keeps from everyone: the configured one, or the one the
    /// fallback settled on.
    pub fn clearance(&self) -> f32 {
        self.clearance
    }

    /// The robot is being led out of an o-space it lingered in ([`RouteConfig::linger_steps`]).
    pub fn leaving(&self) -> bool {
        self.leaving
    }

    /// Forgets the plan (and any lingering): the next [`Route::steer`] replans.
    pub fn reset(&mut self) {
        self.planned = false;
        self.lingered = 0;
        self.best_goal_m = f32::INFINITY;
        self.leaving = false;
    }

    /// The point to head for at step `step` of an episode: replans from `from` on step multiples
    /// of `replan_steps` (and when nothing is planned), then [`Route::waypoint`]. `grouping` is
    /// parallel to `people`.
    pub fn steer(
        &mut self,
        step: u32,
        map: &KnownMap,
        people: &[Person],
        grouping: &Grouping,
        from: [f32; 2],
        goal: [f32; 2],
    ) -> [f32; 2] {
        if !self.planned || step.is_multiple_of(self.cfg.replan_steps) || goal != self.goal {
            self.plan(map, people, grouping, from, goal);
        }
        if self.cfg.linger_steps > 0 && self.watch_linger(from) {
            self.plan(map, people, grouping, from, goal);
        }
        self.waypoint(from)
    }

    /// Counts the steps the robot lingers in an o-space, and switches the field to the way out
    /// of it as [`RouteConfig::linger_steps`] says; true when the robot is out and the way to the
    /// goal must be planned again.
    fn watch_linger(&mut self, from: [f32; 2]) -> bool {
        let inside = self.index(from[0], from[1]).is_some_and(|i| self.in_group[i]);
        let to_goal = (from[0] - self.goal[0]).hypot(from[1] - self.goal[1]);
        // A way that keeps the full clearance has opened (the last plan found one): go.
        let open = !self.exit_field && self.clearance >= self.cfg.clearance_m;
        if !inside || open {
            self.lingered = 0;
            self.best_goal_m = to_goal;
            self.leaving = false;
            // Out (or free to pass): the field is the way out, plan the way on from here.
            return self.exit_field;
        }
        if to_goal < self.best_goal_m - LINGER_PROGRESS_M {
            self.best_goal_m = to_goal;
            self.lingered = 0;
        } else {
            self.lingered = self.lingered.saturating_add(1);
        }
        if self.lingered >= self.cfg.linger_steps {
            self.leaving = true;
        }
        if self.leaving && !self.exit_field {
            self.search_exit();
        }
        false
    }

    fn index(&self, x: f32, y: f32) -> Option<usize> {
        let c = ((x - self.x0) / self.cell).floor();
        let r = ((y - self.y0) / self.cell).floor();
        // NaN fails both comparisons.
        if c >= 0.0 && r >= 0.0 && (c as usize) < self.cols && (r as usize) < self.rows {
            Some(r as usize * self.cols + c as usize)
        } else {
            None
        }
    }

    fn centre(&self, i: usize) -> [f32; 2] {
        [
            self.x0 + ((i % self.cols) as f32 + 0.5) * self.cell,
            self.y0 + ((i / self.cols) as f32 + 0.5) * self.cell,
        ]
    }

    /// Rebuilds the cost-to-goal field for the crowd as it stands, at the configured clearance
    /// or, where no way keeps it from `from`, at the highest fallback clearance that has one.
    /// `grouping` (parallel to `people`) places the o-spaces the route avoids.
    pub fn plan(
        &mut self,
        map: &KnownMap,
        people: &[Person],
        grouping: &Grouping,
        from: [f32; 2],
        goal: [f32; 2],
    ) {
        self.goal = goal;
        self.planned = true;
        self.measure_room(map, people);
        self.mark_groups(people, grouping);
        self.search(self.cfg.clearance_m);
        let step = self.cfg.fallback_step_m;
        if step == 0.0 || self.entry(from).is_some() {
            return;
        }
        // The widest way from `from` bounds the fallback: of the clearances the step walks down to,
        // the first it allows is the first a search would reach `from` at (a way at one clearance
        // is a way at any lower one), so one search follows instead of one per step, which keeps
        // the observe stage's worst case at three passes over the grid.
        let widest = self.widest_from(from);
        let mut clearance = self.cfg.clearance_m;
        // Validated: the step is at least 1 mm, so this ends.
        while clearance - step >= self.cfg.fallback_min_m {
            clearance -= step;
            if clearance <= widest {
                break;
            }
        }
        self.search(clearance);
    }

    /// Fills [`Route::widest`] with, per cell, the largest clearance at which a search reaches it
    /// from the goal (Dijkstra's order with "the smallest room so far" in place of a summed cost,
    /// the same steps as [`Route::search`]), and returns the largest within the entry span of
    /// `from` (negative infinity where none is reached).
    fn widest_from(&mut self, from: [f32; 2]) -> f32 {
        let n = self.cols * self.rows;
        self.widest[..n].fill(f32::NEG_INFINITY);
        let (Some(g), Some(f)) = (self.index(self.goal[0], self.goal[1]), self.index(from[0], from[1]))
        else {
            return f32::NEG_INFINITY;
        };
        // Widths are >= 0 (distances) or +inf, whose bits order as the floats do: the heap's
        // smallest key is the widest cell.
        let key = |w: f32| u32::MAX - w.to_bits();
        self.heap.clear();
        self.widest[g] = f32::INFINITY;
        self.heap.push(Reverse((key(f32::INFINITY), g as u32)));
        while let Some(Reverse((k, i))) = self.heap.pop() {
            let i = i as usize;
            if k > key(self.widest[i]) {
                continue;
            }
            for s in steps(&self.room, self.cols, self.rows, i) {
                let through = self.widest[i].min(s.room);
                if through >= 0.0 && through > self.widest[s.to] && self.heap.len() < self.heap.capacity() {
                    self.widest[s.to] = through;
                    self.heap.push(Reverse((key(through), s.to as u32)));
                }
            }
        }
        around(self.cols, self.rows, f, self.entry_span())
            .map(|(j, _, _)| self.widest[j])
            .fold(f32::NEG_INFINITY, f32::max)
    }

    /// Lays the grid over `map` and fills [`Route::room`] from the walls and `people`.
    fn measure_room(&mut self, map: &KnownMap, people: &[Person]) {
        let (w, d) = (map.width(), map.depth());
        let fits = |cell: f32| (w / cell).ceil() * (d / cell).ceil() <= ROUTE_CELLS as f32;
        let mut cell = self.cfg.cell_m;
        if !fits(cell) {
            cell = (w * d / ROUTE_CELLS as f32).sqrt();
            while !fits(cell) {
                cell *= 1.01;
            }
        }
        self.cell = cell;
        self.x0 = map.x_min;
        self.y0 = map.y_min;
        let finite = w.is_finite() && d.is_finite() && w > 0.0 && d > 0.0 && cell.is_finite();
        (self.cols, self.rows) =
            if finite { ((w / cell).ceil() as usize, (d / cell).ceil() as usize) } else { (0, 0) };
        let n = self.cols * self.rows;
        for i in 0..n {
            let [x, y] = self.centre(i);
            let wall_ok = map.wall_clearance(x, y) > self.cfg.robot_radius_m;
            self.room[i] = if wall_ok { f32::INFINITY } else { f32::NEG_INFINITY };
        }
        // Each person sets the room of the cells within the clearance and comfort margin of its
        // centre; no plan looks farther.
        let span = ((self.cfg.clearance_m + self.cfg.comfort_m) / cell).ceil() as isize + 1;
        for p in people.iter().filter(|p| p.x.is_finite() && p.y.is_finite()) {
            let Some(pc) =
                self.index(p.x.clamp(map.x_min, map.x_max - 1e-4), p.y.clamp(map.y_min, map.y_max - 1e-4))
            else {
                continue;
            };
            for (i, _, _) in around(self.cols, self.rows, pc, span) {
                let [x, y] = self.centre(i);
                self.room[i] = self.room[i].min((x - p.x).hypot(y - p.y));
            }
        }
    }

    /// Marks the cells whose centre lies in the o-space of a group of `grouping` (none when the
    /// route ignores groups): only the cells within each group's bounds are tested.
    fn mark_groups(&mut self, people: &[Person], grouping: &Grouping) {
        let n = self.cols * self.rows;
        self.in_group[..n].fill(false);
        let uses_groups = self.cfg.ospace_steps > 0.0 || self.cfg.linger_steps > 0;
        if !uses_groups || n == 0 {
            return;
        }
        let (x0, y0, cell, cols, rows) = (self.x0, self.y0, self.cell, self.cols, self.rows);
        // Cell columns (or rows) whose centres lie within [lo, hi] along one axis.
        let span = |lo: f32, hi: f32, origin: f32, count: usize| {
            let first = ((lo - origin) / cell - 0.5).ceil().max(0.0);
            let last = ((hi - origin) / cell - 0.5).floor().min(count as f32 - 1.0);
            // NaN bounds fail the comparison and give an empty range.
            if first <= last {
                first as usize..last as usize + 1
            } else {
                0..0
            }
        };
        let in_group = &mut self.in_group;
        for_each_group(people, grouping, |members| {
            let [bx0, by0, bx1, by1] = ospace_bounds(members);
            for r in span(by0, by1, y0, rows) {
                for c in span(bx0, bx1, x0, cols) {
                    let centre = [x0 + (c as f32 + 0.5) * cell, y0 + (r as f32 + 0.5) * cell];
                    let i = r * cols + c;
                    in_group[i] = in_group[i] || in_ospace(centre, members);
                }
            }
        });
    }

    /// Extra cost of leaving the cell (the comfort margin beyond the current clearance, and the
    /// o-space cost), octile units.
    fn extra(&self, i: usize) -> u32 {
        let beyond = self.room[i] - self.clearance;
        let comfort = self.cfg.comfort_m;
        let near = if comfort > 0.0 && (0.0..comfort).contains(&beyond) {
            (self.cfg.comfort_steps * STRAIGHT as f32 * (1.0 - beyond / comfort)).round() as u32
        } else {
            0
        };
        // Only while a way keeps the full clearance: where the fallback lowered it, people must step
        // aside for the robot anyway, and it heads for the widest gap as without groups.
        let full = self.clearance >= self.cfg.clearance_m;
        let group = if full && self.in_group[i] {
            (self.cfg.ospace_steps * STRAIGHT as f32).round() as u32
        } else {
            0
        };
        near + group
    }

    /// The cost-to-goal field for routes keeping `clearance` from everyone.
    fn search(&mut self, clearance: f32) {
        self.clearance = clearance;
        self.exit_field = false;
        let n = self.cols * self.rows;
        self.cost[..n].fill(UNREACHED);
        // The goal's cell seeds the search even when someone stands near it: the route leads
        // there, the governor decides how close the robot gets.
        let Some(g) = self.index(self.goal[0], self.goal[1]) else { return };
        self.heap.clear();
        self.cost[g] = 0;
        self.heap.push(Reverse((0, g as u32)));
        self.relax(clearance);
    }

    /// Dijkstra's algorithm from the cells on the heap (their costs set), over steps that keep
    /// `clearance`.
    fn relax(&mut self, clearance: f32) {
        while let Some(Reverse((c, i))) = self.heap.pop() {
            let i = i as usize;
            if c > self.cost[i] {
                continue;
            }
            let leave = self.extra(i);
            // A step keeps the clearance when all the room it passes does.
            for s in steps(&self.room, self.cols, self.rows, i).filter(|s| s.room >= clearance) {
                let through = c + s.cost + leave;
                if through < self.cost[s.to] && self.heap.len() < self.heap.capacity() {
                    self.cost[s.to] = through;
                    self.heap.push(Reverse((through, s.to as u32)));
                }
            }
        }
    }

    /// The field of the ways out of every o-space at the current clearance: every cell outside all
    /// o-spaces with that room is a goal (cost 0); the walk then leads to the nearest.
    fn search_exit(&mut self) {
        self.exit_field = true;
        let n = self.cols * self.rows;
        self.cost[..n].fill(UNREACHED);
        self.heap.clear();
        for i in 0..n {
            if !self.in_group[i] && self.room[i] >= self.clearance && self.heap.len() < self.heap.capacity() {
                self.cost[i] = 0;
                self.heap.push(Reverse((0, i as u32)));
            }
        }
        self.relax(self.clearance);
    }

    /// How far around the robot's cell [`Route::entry`] looks for the route, cells.
    fn entry_span(&self) -> isize {
        (self.cfg.clearance_m / self.cell).ceil() as isize
    }

    /// Where the route from `from` enters the grid: `from`'s cell when a route leads from it,
    /// else the reachable cell within the clearance of `from` that is cheapest counting the
    /// distance to it (the robot may stand closer to someone than the route keeps).
    fn entry(&self, from: [f32; 2]) -> Option<usize> {
        let i = self.index(from[0], from[1])?;
        if self.cost[i] != UNREACHED {
            return Some(i);
        }
        let mut best: Option<(u64, usize)> = None;
        for (j, dc, dr) in around(self.cols, self.rows, i, self.entry_span()) {
            if self.cost[j] == UNREACHED {
                continue;
            }
            let to = STRAIGHT as u64 * dc.max(dr) + (DIAGONAL - STRAIGHT) as u64 * dc.min(dr);
            let total = to + u64::from(self.cost[j]);
            if best.is_none_or(|(b, _)| total < b) {
                best = Some((total, j));
            }
        }
        best.map(|(_, j)| j)
    }

    /// A route leads from `from` to the goal under the current plan.
    pub fn reachable(&self, from: [f32; 2]) -> bool {
        self.planned && self.entry(from).is_some()
    }

    /// The point `lookahead_m` along the route from `from` (the goal itself when it is nearer),
    /// or the goal when no route leads from `from`.
    pub fn waypoint(&self, from: [f32; 2]) -> [f32; 2] {
        let Some(mut i) = self.planned.then(|| self.entry(from)).flatten() else { return self.goal };
        // Walk down the field, one cell at a time, to the point the lookahead reaches.
        let cells = (self.cfg.lookahead_m / self.cell).ceil() as usize;
        for _ in 0..cells {
            if self.cost[i] == 0 {
                // The way out ends at the nearest cell outside every o-space.
                return if self.exit_field { self.centre(i) } else { self.goal };
            }
            // The neighbour the field came from: its cost plus the step and its comfort cost (the
            // search charges a cell's when it leaves it) equals ours. Among several, the first in
            // the fixed order (determinism).
            let came_from = steps(&self.room, self.cols, self.rows, i).find(|s| {
                let j = s.to;
                self.cost[j] != UNREACHED && self.cost[j] + s.cost + self.extra(j) == self.cost[i]
            });
            match came_from {
                Some(s) => i = s.to,
                None => break,
            }
        }
        self.centre(i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hall() -> KnownMap {
        KnownMap::new(0.0, 0.0, 10.0, 4.0)
    }

    fn person(x: f32, y: f32) -> Person {
        Person::new(0, x, y, 0.0)
    }

    #[test]
    fn an_empty_hall_heads_straight_for_the_goal() {
        let mut r = Route::new(RouteConfig::governed(0.56, 0.3)).unwrap();
        r.plan(&hall(), &[], &Grouping::default(), [1.0, 2.0], [9.0, 2.0]);
        let p = r.waypoint([1.0, 2.0]);
        assert!((p[1] - 2.0).abs() < 0.06 && (p[0] - 2.0).abs() < 0.1, "{p:?}");
        // Within the lookahead of the goal, the goal itself.
        assert_eq!(r.waypoint([8.5, 2.0]), [9.0, 2.0]);
    }

    #[test]
    fn a_wall_of_people_with_one_wide_gap_routes_through_the_gap() {
        // People across the hall at x = 5 every 0.5 m, except between y = 2 and y = 4.
        let mut people = Vec::new();
        let mut y = 0.0;
        while y <= 4.0 {
            if (y - 3.0f32).abs() > 0.7 {
                people.push(person(5.0, y));
            }
            y += 0.5;
        }
        let mut r = Route::new(RouteConfig { lookahead_m: 3.0, ..RouteConfig::governed(0.56, 0.3) }).unwrap();
        r.plan(&hall(), &people, &Grouping::default(), [3.0, 1.0], [9.0, 1.0]);
        assert!(r.reachable([3.0, 1.0]));
        assert_eq!(r.clearance(), 0.56);
        let p = r.waypoint([3.0, 1.0]);
        // Three metres along, the route has climbed towards the gap, not gone straight at the goal.
        assert!(p[1] > 2.0, "{p:?}");
        // A clearance wider than the gap's half-width leaves no route: without the fallback the
        // goal is the waypoint.
        let tight = RouteConfig { lookahead_m: 3.0, ..RouteConfig::governed(1.05, 0.3) };
        let mut r = Route::new(RouteConfig { fallback_step_m: 0.0, ..tight }).unwrap();
        r.plan(&hall(), &people, &Grouping::default(), [3.0, 1.0], [9.0, 1.0]);
        assert!(!r.reachable([3.0, 1.0]));
        assert_eq!(r.waypoint([3.0, 1.0]), [9.0, 1.0]);
        // With it, the route keeps what the gap allows and still leads there.
        let mut r = Route::new(tight).unwrap();
        r.plan(&hall(), &people, &Grouping::default(), [3.0, 1.0], [9.0, 1.0]);
        assert!(r.reachable([3.0, 1.0]));
        // The gap between the people at y = 2 and y = 4 keeps 1 m at its centre.
        assert!(r.clearance() < 1.0 && r.clearance() > 0.9, "{}", r.clearance());
        assert!(r.waypoint([3.0, 1.0])[1] > 2.0);
    }

    #[test]
    fn where_no_gap_keeps_the_clearance_the_route_heads_for_the_widest() {
        // People across the hall every 0.6 m, but for one gap of 0.9 m centred at y = 3.05, far
        // from the straight line at y = 1: no way keeps 0.54 m, the gap keeps 0.45 m.
        let people: Vec<Person> = [0.2, 0.8, 1.4, 2.0, 2.6, 3.5].iter().map(|&y| person(5.0, y)).collect();
        let cfg = RouteConfig { lookahead_m: 3.0, ..RouteConfig::governed(0.54, 0.25) };
        let mut r = Route::new(cfg).unwrap();
        r.plan(&hall(), &people, &Grouping::default(), [2.0, 1.0], [8.0, 1.0]);
        assert!(
            r.clearance() < 0.45 && r.clearance() >= 0.45 - cfg.fallback_step_m - 0.04,
            "{}",
            r.clearance()
        );
        let p = r.waypoint([2.0, 1.0]);
        assert!(p[1] > 2.0, "heads for the gap, not straight at the goal: {p:?}");
        // Below the lowest fallback clearance there is no route: the goal again.
        let mut r = Route::new(RouteConfig { fallback_min_m: 0.46, ..cfg }).unwrap();
        r.plan(&hall(), &people, &Grouping::default(), [2.0, 1.0], [8.0, 1.0]);
        assert!(!r.reachable([2.0, 1.0]));
        assert_eq!(r.waypoint([2.0, 1.0]), [8.0, 1.0]);
    }

    #[test]
    fn the_comfort_margin_takes_a_roomier_gap_that_is_not_much_longer() {
        // A gap of 0.6 m half-width straight ahead (people at y = 1.0 and 2.2), a roomier one
        // between the person at 2.2 and the wall, about 1.1 m longer to drive.
        let people = [person(5.0, 0.0), person(5.0, 0.5), person(5.0, 1.0), person(5.0, 2.2)];
        let shortest = RouteConfig { lookahead_m: 3.0, ..RouteConfig::governed(0.56, 0.3) };
        let (from, goal) = ([3.0, 1.6], [9.0, 1.6]);
        let mut r = Route::new(RouteConfig { comfort_m: 0.0, ..shortest }).unwrap();
        r.plan(&hall(), &people, &Grouping::default(), from, goal);
        let p = r.waypoint(from);
        assert!((p[1] - 1.6).abs() < 0.2, "the shortest way goes straight through: {p:?}");
        let mut roomy = Route::new(RouteConfig { comfort_m: 0.3, comfort_steps: 4.0, ..shortest }).unwrap();
        roomy.plan(&hall(), &people, &Grouping::default(), from, goal);
        let p = roomy.waypoint(from);
        assert!(p[1] > 2.3, "the comfort margin goes round by the wider gap: {p:?}");
    }

    /// Every cell the route walks through from `from`, one lookahead of a cell at a time.
    fn walk(r: &Route, from: [f32; 2]) -> Vec<[f32; 2]> {
        let mut p = from;
        let mut path = vec![p];
        for _ in 0..400 {
            let next = r.waypoint(p);
            if next == p || next == r.goal {
                break;
            }
            p = next;
            path.push(p);
        }
        path
    }

    #[test]
    fn a_group_aware_route_goes_round_a_conversation_and_crosses_it_only_where_no_way_round_exists() {
        // A pair talking across the straight way, 1.4 m apart: between them there is room for the
        // governed robot (0.7 m from each), round them too (the hall is 4 m deep).
        let people = [person(5.0, 1.3), person(5.0, 2.7), person(8.0, 0.4)];
        let grouping = Grouping::from_labels(&[0, 0, 1]).unwrap();
        let members = [[5.0, 1.3], [5.0, 2.7]];
        let cfg = RouteConfig { lookahead_m: 0.05, ..RouteConfig::governed(0.56, 0.3) };
        let (from, goal) = ([1.0, 2.0], [9.0, 2.0]);
        let crossings = |ospace_steps: f32, people: &[Person], grouping: &Grouping| {
            let mut r = Route::new(RouteConfig { ospace_steps, ..cfg }).unwrap();
            r.plan(&hall(), people, grouping, from, goal);
            walk(&r, from).iter().filter(|p| in_ospace(**p, &members)).count()
        };
        assert!(crossings(0.0, &people, &grouping) > 10, "unaware, the shortest way runs between them");
        assert_eq!(crossings(4.0, &people, &grouping), 0, "aware, it goes round");
        // Without the grouping, the same people are strangers and the route runs between them.
        assert!(crossings(4.0, &people, &Grouping::singletons(3).unwrap()) > 10);
        // A wall of people on both sides of the pair: the only way runs between them, and the
        // group-aware route still takes it (the o-space cost is soft).
        let mut closed = people.to_vec();
        for k in 0..4 {
            closed.push(person(5.0, 0.1 + 0.3 * k as f32 - 0.1));
            closed.push(person(5.0, 3.0 + 0.3 * k as f32));
        }
        let closed_grouping = Grouping::from_labels(&[0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9]).unwrap();
        assert!(crossings(4.0, &closed, &closed_grouping) > 10);
        // Closer together, the pair leaves less than the clearance: the fallback plans at a lower
        // one, and there the route ignores groups (the widest gap, as without them).
        // A stranger above them leaves a second gap as narrow, which a group cost would prefer.
        let mut tight = vec![person(5.0, 1.5), person(5.0, 2.5), person(8.0, 0.4), person(5.0, 3.5)];
        tight.extend((0..4).map(|k| person(5.0, 0.3 * k as f32)));
        let tight_grouping = Grouping::from_labels(&[0, 0, 1, 2, 3, 4, 5, 6]).unwrap();
        let tight_members = [[5.0, 1.5], [5.0, 2.5]];
        let walk_at = |ospace_steps: f32| {
            let mut r = Route::new(RouteConfig { ospace_steps, ..cfg }).unwrap();
            r.plan(&hall(), &tight, &tight_grouping, from, goal);
            assert!(r.clearance() < cfg.clearance_m, "{}", r.clearance());
            walk(&r, from)
        };
        let plain = walk_at(0.0);
        assert!(plain.iter().any(|p| in_ospace(*p, &tight_members)), "the widest gap is the pair's");
        assert_eq!(walk_at(4.0), plain);
    }

    #[test]
    fn a_robot_lingering_in_a_conversation_where_no_way_keeps_the_clearance_heads_out_of_it() {
        // A pair 1.0 m apart talks across the straight way at x = 5, strangers close the hall on
        // both sides of them: the only way runs between them, below the clearance (the
        // fallback's plan), and the robot stands in their o-space, held there.
        let mut people = vec![person(5.0, 1.5), person(5.0, 2.5)];
        people.extend((0..5).map(|k| person(5.0, 0.3 * k as f32 - 0.1)));
        people.extend((0..5).map(|k| person(5.0, 2.9 + 0.3 * k as f32)));
        let labels: Vec<usize> = [0, 0].into_iter().chain(1..11).collect();
        let grouping = Grouping::from_labels(&labels).unwrap();
        let members = [[5.0, 1.5], [5.0, 2.5]];
        let (from, goal) = ([4.6, 2.0], [9.0, 2.0]);
        assert!(in_ospace(from, &members));
        let cfg = RouteConfig { ospace_steps: 4.0, linger_steps: 30, ..RouteConfig::governed(0.56, 0.3) };
        let mut r = Route::new(cfg).unwrap();
        let mut stayer = Route::new(RouteConfig { linger_steps: 0, ..cfg }).unwrap();
        for step in 0..30 {
            let p = r.steer(step, &hall(), &people, &grouping, from, goal);
            assert!(r.clearance() < cfg.clearance_m, "the fallback plans");
            assert!(!r.leaving, "step {step}: not yet lingering");
            assert_eq!(p, stayer.steer(step, &hall(), &people, &grouping, from, goal), "step {step}");
        }
        // The 30th step without coming closer to the goal: the route leads out of the o-space,
        // to the nearest place outside it, while the robot that stays heads on through it.
        let out = r.steer(30, &hall(), &people, &grouping, from, goal);
        assert!(r.leaving);
        assert!(!in_ospace(out, &members), "{out:?}");
        assert!(out[0] < 5.0, "back the way it came: {out:?}");
        assert!(stayer.steer(30, &hall(), &people, &grouping, from, goal)[0] > 5.0, "through the pair");
        // Still leaving after a replan, while it is inside.
        assert!(!in_ospace(r.steer(40, &hall(), &people, &grouping, from, goal), &members));
        // Out, it plans the way on again (the fallback's, through the pair).
        let p = r.steer(41, &hall(), &people, &grouping, out, goal);
        assert!(!r.leaving);
        let mut fresh = Route::new(RouteConfig { linger_steps: 0, ..cfg }).unwrap();
        assert_eq!(p, fresh.steer(0, &hall(), &people, &grouping, out, goal));
        assert!(p[0] > 5.0, "{p:?}");
        // Coming closer to the goal inside the o-space is passing through it, not lingering.
        let mut passer = Route::new(cfg).unwrap();
        for step in 0..60 {
            let x = 4.6 + 0.01 * step as f32;
            passer.steer(step, &hall(), &people, &grouping, [x, 2.0], goal);
            assert!(!passer.leaving, "step {step}");
        }
    }

    #[test]
    fn a_robot_closer_to_someone_than_the_clearance_still_finds_the_route() {
        let people = [person(3.0, 2.0)];
        let mut r = Route::new(RouteConfig::governed(0.56, 0.3)).unwrap();
        r.plan(&hall(), &people, &Grouping::default(), [3.3, 2.0], [9.0, 2.0]);
        assert!(r.reachable([3.3, 2.0]));
        let p = r.waypoint([3.3, 2.0]);
        assert!(p[0] > 3.3, "{p:?}");
    }

    #[test]
    fn the_fallback_settles_on_the_highest_step_a_search_reaches_the_robot_at() {
        // Against the definition: plain routes (no fallback) at each clearance the step walks
        // down to, the first that reaches the robot. Random crowds from a fixed generator.
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 40) as f32 / (1u64 << 24) as f32
        };
        let cfg = RouteConfig::governed(0.54, 0.25);
        let (from, goal) = ([1.0, 2.0], [9.0, 2.0]);
        let mut fell_back = 0;
        for _ in 0..40 {
            let people: Vec<Person> = (0..14).map(|_| person(3.0 + 4.0 * next(), 4.0 * next())).collect();
            let mut r = Route::new(cfg).unwrap();
            r.plan(&hall(), &people, &Grouping::default(), from, goal);
            let mut expected = cfg.clearance_m;
            loop {
                let mut plain =
                    Route::new(RouteConfig { clearance_m: expected, fallback_step_m: 0.0, ..cfg }).unwrap();
                plain.plan(&hall(), &people, &Grouping::default(), from, goal);
                if plain.reachable(from) || expected - cfg.fallback_step_m < cfg.fallback_min_m {
                    break;
                }
                expected -= cfg.fallback_step_m;
            }
            assert_eq!(r.clearance(), expected);
            fell_back += usize::from(expected < cfg.clearance_m);
        }
        // The crowds exercise the fallback, not only the plain route.
        assert!(fell_back >= 5, "{fell_back}");
    }

    #[test]
    fn bad_input_never_panics() {
        let mut r = Route::new(RouteConfig::governed(0.56, 0.3)).unwrap();
        let people = [person(f32::NAN, 1.0), person(1e30, -1e30)];
        r.plan(&hall(), &people, &Grouping::default(), [0.5, f32::NAN], [f32::NAN, 2.0]);
        assert_eq!(r.waypoint([f32::INFINITY, 0.0])[1], 2.0);
        let huge = KnownMap::new(0.0, 0.0, 1000.0, 800.0);
        r.plan(&huge, &people, &Grouping::default(), [10.0, 10.0], [900.0, 400.0]);
        let p = r.waypoint([10.0, 10.0]);
        assert!(p[0].is_finite() && p[1].is_finite());
        assert!(Route::new(RouteConfig { cell_m: 0.0, ..RouteConfig::governed(0.5, 0.3) }).is_err());
        let looping = RouteConfig { fallback_step_m: 1e-9, ..RouteConfig::governed(0.5, 0.3) };
        assert!(Route::new(looping).is_err());
        let above = RouteConfig { fallback_min_m: 0.6, ..RouteConfig::governed(0.5, 0.3) };
        assert!(Route::new(above).is_err());
    }
}
