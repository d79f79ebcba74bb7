//! [`Program`]: a list of expressions compiled together into one straight-line
//! tape, evaluated over structure-of-arrays blocks of paths.
//!
//! Compilation shares every common subexpression (the entries of a Jacobian reuse the
//! drift's terms) and sorts each operation by what it depends on:
//!
//! * **constant** — folded at compile time (parameters are numbers by then);
//! * **step** — reads the step inputs only (`t`, observations): evaluated once per
//!   call, not per path;
//! * **path** — evaluated over the block, [`CHUNK`] paths at a time: each operation
//!   is one tight loop over the chunk, so its dispatch is paid once per chunk and
//!   the loop vectorises; the registers of a chunk are reused as soon as their last
//!   reader has run, so they stay in the first-level cache.
//!
//! The values are exactly those of [`Expr::eval`] (the same operations in the same
//! order on every path), whatever the block size.

use crate::ast::{BinOp, Expr, Func, Var, small_integer};
use std::cell::RefCell;
use std::collections::HashMap;

/// Paths per chunk of block evaluation.
pub const CHUNK: usize = 128;

/// One operation of the tape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Op {
    Neg,
    Bin(BinOp),
    /// `a ^ n` for an integer literal `n`.
    Powi(i32),
    Call(Func),
}

impl Op {
    #[inline(always)]
    fn apply(self, a: f64, b: f64) -> f64 {
        match self {
            Op::Neg => -a,
            Op::Bin(op) => op.apply(a, b),
            Op::Powi(n) => powi(a, n),
            Op::Call(f) => f.apply(a, b),
        }
    }
}

#[inline(always)]
fn powi(a: f64, n: i32) -> f64 {
    match n {
        2 => a * a,
        3 => a * a * a,
        n => a.powi(n),
    }
}

/// Where an operand comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Src {
    /// A scalar: a constant, a step input or a step result.
    Scalar(u32),
    /// A path input.
    Input(u32),
    /// A path register.
    Reg(u32),
    /// An output, written in place by its instruction.
    Out(u32),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Key {
    Num(u64),
    Var(Var),
    Op(Op, u32, Option<u32>),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Level {
    Const,
    Step,
    Path,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Instr {
    op: Op,
    a: Src,
    b: Option<Src>,
    /// The scalar slot (step instructions), register (path instructions) or, with
    /// `to_output`, the output written.
    out: u32,
    /// Whether a path instruction writes an output directly (its value is read by no
    /// later instruction and is the value of exactly one output).
    to_output: bool,
}

/// Expressions compiled together; see the module documentation.
#[derive(Debug, Clone, PartialEq)]
pub struct Program {
    path_inputs: usize,
    step_inputs: usize,
    /// `scalars = constants ++ step inputs ++ step results`.
    constants: Vec<f64>,
    step_results: usize,
    step_code: Vec<Instr>,
    path_code: Vec<Instr>,
    registers: usize,
    outputs: Vec<Src>,
    /// Per output: whether it reads a path input.
    output_on_path: Vec<bool>,
}

struct Compiler {
    keys: HashMap<Key, u32>,
    nodes: Vec<(Key, Level)>,
    path_inputs: usize,
    step_inputs: usize,
}

impl Compiler {
    fn intern(&mut self, key: Key, level: Level) -> u32 {
        if let Some(&id) = self.keys.get(&key) {
            return id;
        }
        let id = self.nodes.len() as u32;
        self.nodes.push((key, level));
        self.keys.insert(key, id);
        id
    }

    fn level(&self, id: u32) -> Level {
        self.nodes[id as usize].1
    }

    fn op(&mut self, op: Op, a: u32, b: Option<u32>) -> u32 {
        let mut level = self.level(a);
        if let Some(b) = b {
            level = match (level, self.level(b)) {
                (Level::Path, _) | (_, Level::Path) => Level::Path,
                (Level::Step, _) | (_, Level::Step) => Level::Step,
                _ => Level::Const,
            };
        }
        self.intern(Key::Op(op, a, b), level)
    }

    fn add(&mut self, e: &Expr) -> u32 {
        match e {
            Expr::Num(v) => self.intern(Key::Num(v.to_bits()), Level::Const),
            Expr::Var(v) => {
                match *v {
                    Var::Path(i) => assert!(i < self.path_inputs, "path input {i} out of range"),
                    Var::Step(i) => assert!(i < self.step_inputs, "step input {i} out of range"),
                }
                let level = match v {
                    Var::Path(_) => Level::Path,
                    Var::Step(_) => Level::Step,
                };
                self.intern(Key::Var(*v), level)
            }
            Expr::Neg(a) => {
                let a = self.add(a);
                self.op(Op::Neg, a, None)
            }
            Expr::Bin(BinOp::Pow, a, b) if b.as_num().and_then(small_integer).is_some() => {
                let n = b.as_num().and_then(small_integer).expect("checked");
                let a = self.add(a);
                self.op(Op::Powi(n), a, None)
            }
            Expr::Bin(op, a, b) => {
                let a = self.add(a);
                let b = self.add(b);
                self.op(Op::Bin(*op), a, Some(b))
            }
            Expr::Call(f, a, b) => {
                let a = self.add(a);
                let b = b.as_ref().map(|b| self.add(b));
                self.op(Op::Call(*f), a, b)
            }
        }
    }
}

impl Program {
    /// Compiles `outputs`, which read path inputs `0..path_inputs` and step inputs
    /// `0..step_inputs`.
    ///
    /// # Panics
    /// If an expression reads an input beyond those counts (a bug of the caller:
    /// names are resolved by the [`crate::Scope`] it built).
    pub fn compile(outputs: &[Expr], path_inputs: usize, step_inputs: usize) -> Program {
        let mut c = Compiler {
            keys: HashMap::new(),
            nodes: Vec::new(),
            path_inputs,
            step_inputs,
        };
        let roots: Vec<u32> = outputs.iter().map(|e| c.add(e)).collect();
        let nodes = c.nodes;

        // Which nodes the outputs need (the tape is topological: operands first).
        let mut needed = vec![false; nodes.len()];
        for &r in &roots {
            needed[r as usize] = true;
        }
        for id in (0..nodes.len()).rev() {
            if needed[id]
                && let Key::Op(_, a, b) = nodes[id].0
            {
                needed[a as usize] = true;
                if let Some(b) = b {
                    needed[b as usize] = true;
                }
            }
        }

        // Constants: folded now, in tape order.
        let mut src: Vec<Option<Src>> = vec![None; nodes.len()];
        let mut constants = Vec::new();
        let mut values = vec![0.0; nodes.len()];
        for (id, (key, level)) in nodes.iter().enumerate() {
            if *level != Level::Const {
                continue;
            }
            values[id] = match *key {
                Key::Num(bits) => f64::from_bits(bits),
                Key::Op(op, a, b) => {
                    op.apply(values[a as usize], b.map_or(0.0, |b| values[b as usize]))
                }
                Key::Var(_) => unreachable!("inputs are never constant"),
            };
            if needed[id] {
                src[id] = Some(Src::Scalar(constants.len() as u32));
                constants.push(values[id]);
            }
        }
        let first_step_input = constants.len() as u32;
        let first_step_result = first_step_input + step_inputs as u32;

        // Step code, then path code with registers reused after their last reader.
        let mut step_code = Vec::new();
        let mut path_ids = Vec::new();
        for (id, (key, level)) in nodes.iter().enumerate() {
            if !needed[id] {
                continue;
            }
            match (*key, *level) {
                (Key::Var(Var::Step(i)), _) => {
                    src[id] = Some(Src::Scalar(first_step_input + i as u32));
                }
                (Key::Var(Var::Path(i)), _) => src[id] = Some(Src::Input(i as u32)),
                (Key::Op(op, a, b), Level::Step) => {
                    let out = first_step_result + step_code.len() as u32;
                    step_code.push(Instr {
                        op,
                        a: src[a as usize].expect("operands come first"),
                        b: b.map(|b| src[b as usize].expect("operands come first")),
                        out,
                        to_output: false,
                    });
                    src[id] = Some(Src::Scalar(out));
                }
                (Key::Op(..), Level::Path) => path_ids.push(id),
                _ => {}
            }
        }
        let mut last_use = vec![0usize; nodes.len()];
        for (pos, &id) in path_ids.iter().enumerate() {
            if let Key::Op(_, a, b) = nodes[id].0 {
                last_use[a as usize] = pos;
                if let Some(b) = b {
                    last_use[b as usize] = pos;
                }
            }
        }
        // A node read by no instruction and the root of exactly one output is
        // computed straight into that output.
        let mut read = vec![false; nodes.len()];
        for &id in &path_ids {
            if let Key::Op(_, a, b) = nodes[id].0 {
                read[a as usize] = true;
                if let Some(b) = b {
                    read[b as usize] = true;
                }
            }
        }
        let mut direct: HashMap<u32, u32> = HashMap::new();
        for (j, &r) in roots.iter().enumerate() {
            let once = roots.iter().filter(|&&q| q == r).count() == 1;
            if once && !read[r as usize] {
                direct.insert(r, j as u32);
            }
        }
        for &r in &roots {
            last_use[r as usize] = usize::MAX;
        }
        let mut free: Vec<u32> = Vec::new();
        let mut registers = 0u32;
        let mut path_code = Vec::new();
        for (pos, &id) in path_ids.iter().enumerate() {
            let Key::Op(op, a, b) = nodes[id].0 else {
                unreachable!("path code holds operations only")
            };
            let sa = src[a as usize].expect("operands come first");
            let sb = b.map(|b| src[b as usize].expect("operands come first"));
            if let Some(&j) = direct.get(&(id as u32)) {
                path_code.push(Instr {
                    op,
                    a: sa,
                    b: sb,
                    out: j,
                    to_output: true,
                });
                src[id] = Some(Src::Out(j));
            } else {
                // The output register is taken before the operands' are released, so
                // an instruction never writes a register it reads.
                let out = free.pop().unwrap_or_else(|| {
                    registers += 1;
                    registers - 1
                });
                path_code.push(Instr {
                    op,
                    a: sa,
                    b: sb,
                    out,
                    to_output: false,
                });
                src[id] = Some(Src::Reg(out));
            }
            let mut release = |operand: u32, s: Src| {
                if let Src::Reg(r) = s
                    && last_use[operand as usize] == pos
                    && !free.contains(&r)
                {
                    free.push(r);
                }
            };
            release(a, sa);
            if let (Some(b), Some(sb)) = (b, sb) {
                release(b, sb);
            }
        }
        let output_on_path = outputs.iter().map(Expr::depends_on_path).collect();
        Program {
            path_inputs,
            step_inputs,
            constants,
            step_results: step_code.len(),
            step_code,
            path_code,
            registers: registers as usize,
            outputs: roots
                .iter()
                .map(|&r| src[r as usize].expect("outputs are compiled"))
                .collect(),
            output_on_path,
        }
    }

    /// The number of outputs.
    pub fn outputs(&self) -> usize {
        self.outputs.len()
    }

    /// The number of path inputs.
    pub fn path_inputs(&self) -> usize {
        self.path_inputs
    }

    /// The number of step inputs.
    pub fn step_inputs(&self) -> usize {
        self.step_inputs
    }

    /// Operations per path (the path part of the tape).
    pub fn path_operations(&self) -> usize {
        self.path_code.len()
    }

    /// Operations per call (the step part of the tape).
    pub fn step_operations(&self) -> usize {
        self.step_code.len()
    }

    /// Output `j` as a number, when it reads no input at all.
    pub fn constant_output(&self, j: usize) -> Option<f64> {
        match self.outputs[j] {
            Src::Scalar(s) if (s as usize) < self.constants.len() => {
                Some(self.constants[s as usize])
            }
            _ => None,
        }
    }

    /// Whether output `j` reads a path input.
    pub fn output_depends_on_path(&self, j: usize) -> bool {
        self.output_on_path[j]
    }

    /// The outputs at one point: `out[j]` of path inputs `path` and step inputs `step`.
    pub fn eval(&self, path: &[f64], step: &[f64], out: &mut [f64]) {
        self.eval_block(step, path, 1, out);
    }

    /// The outputs for `n` paths in structure-of-arrays layout: `path[i * n + p]` is
    /// path input `i` of path `p`, and `out[j * n + p]` receives output `j` of path
    /// `p`. The step inputs are shared by all paths.
    pub fn eval_block(&self, step: &[f64], path: &[f64], n: usize, out: &mut [f64]) {
        self.eval_block_parts(step, path, n, &mut [out]);
    }

    /// [`eval_block`](Self::eval_block) with the outputs spread over several arrays:
    /// the first `parts[0].len() / n` outputs go to `parts[0]`, the next ones to
    /// `parts[1]`, and so on (each part in the layout of `eval_block`).
    pub fn eval_block_parts(&self, step: &[f64], path: &[f64], n: usize, parts: &mut [&mut [f64]]) {
        assert_eq!(step.len(), self.step_inputs, "step inputs");
        assert!(path.len() >= self.path_inputs * n, "path inputs");
        // Output j lives in part `place[j].0` at row `place[j].1`.
        let mut place = Vec::with_capacity(self.outputs.len());
        for (p, part) in parts.iter().enumerate() {
            for row in 0..part.len() / n.max(1) {
                if place.len() < self.outputs.len() {
                    place.push((p, row));
                }
            }
        }
        assert_eq!(place.len(), self.outputs.len(), "outputs");
        SCRATCH.with(|scratch| {
            let mut scratch = scratch.borrow_mut();
            let Scratch { scalars, registers } = &mut *scratch;
            scalars.clear();
            scalars.extend_from_slice(&self.constants);
            scalars.extend_from_slice(step);
            scalars.resize(scalars.len() + self.step_results, 0.0);
            for ins in &self.step_code {
                let a = scalar(scalars, ins.a);
                let b = ins.b.map_or(0.0, |b| scalar(scalars, b));
                scalars[ins.out as usize] = ins.op.apply(a, b);
            }
            // Grown, never shrunk: programs of different sizes share the scratch, and a
            // shrink then grow would clear the registers on every call.
            let need = self.registers.max(1) * CHUNK;
            if registers.len() < need {
                registers.resize(need, 0.0);
            }
            let mut base = 0;
            while base < n {
                let len = CHUNK.min(n - base);
                let inputs = Inputs { path, n, base, len };
                for ins in &self.path_code {
                    if ins.to_output {
                        let (p, row) = place[ins.out as usize];
                        let dst = &mut parts[p][row * n + base..row * n + base + len];
                        let arg = |s: Src| read_arg(s, scalars, &inputs, registers);
                        apply(ins.op, dst, arg(ins.a), ins.b.map_or(Arg::S(0.0), arg));
                    } else {
                        run(ins, scalars, &inputs, registers);
                    }
                }
                for (s, &(p, row)) in self.outputs.iter().zip(&place) {
                    let dst = &mut parts[p][row * n + base..row * n + base + len];
                    match *s {
                        Src::Out(_) => {}
                        Src::Scalar(i) => dst.fill(scalars[i as usize]),
                        Src::Input(i) => dst.copy_from_slice(inputs.column(i)),
                        Src::Reg(r) => {
                            let r = r as usize * CHUNK;
                            dst.copy_from_slice(&registers[r..r + len]);
                        }
                    }
                }
                base += len;
            }
        });
    }
}

#[derive(Default)]
struct Scratch {
    scalars: Vec<f64>,
    registers: Vec<f64>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

fn scalar(scalars: &[f64], s: Src) -> f64 {
    match s {
        Src::Scalar(i) => scalars[i as usize],
        _ => unreachable!("step code reads scalars only"),
    }
}

struct Inputs<'a> {
    path: &'a [f64],
    n: usize,
    base: usize,
    len: usize,
}

impl<'a> Inputs<'a> {
    fn column(&self, i: u32) -> &'a [f64] {
        let start = i as usize * self.n + self.base;
        &self.path[start..start + self.len]
    }
}

/// An operand of a path instruction: one value for the chunk, or one per path.
#[derive(Clone, Copy)]
enum Arg<'a> {
    S(f64),
    V(&'a [f64]),
}

fn run(ins: &Instr, scalars: &[f64], inputs: &Inputs<'_>, registers: &mut [f64]) {
    let o = ins.out as usize;
    let len = inputs.len;
    let (lo, rest) = registers.split_at_mut(o * CHUNK);
    let (dst, hi) = rest.split_at_mut(CHUNK);
    let dst = &mut dst[..len];
    let arg = |s: Src| -> Arg<'_> {
        match s {
            Src::Scalar(i) => Arg::S(scalars[i as usize]),
            Src::Input(i) => Arg::V(inputs.column(i)),
            Src::Reg(r) => {
                let r = r as usize;
                debug_assert_ne!(r, o, "an instruction never reads its own register");
                if r < o {
                    Arg::V(&lo[r * CHUNK..r * CHUNK + len])
                } else {
                    let s = (r - o - 1) * CHUNK;
                    Arg::V(&hi[s..s + len])
                }
            }
            Src::Out(_) => unreachable!("an output written in place is read by no instruction"),
        }
    };
    let a = arg(ins.a);
    let b = ins.b.map_or(Arg::S(0.0), arg);
    apply(ins.op, dst, a, b);
}

/// An operand of an instruction that writes an output (every register is readable).
fn read_arg<'a>(s: Src, scalars: &[f64], inputs: &Inputs<'a>, registers: &'a [f64]) -> Arg<'a> {
    match s {
        Src::Scalar(i) => Arg::S(scalars[i as usize]),
        Src::Input(i) => Arg::V(inputs.column(i)),
        Src::Reg(r) => {
            let r = r as usize * CHUNK;
            Arg::V(&registers[r..r + inputs.len])
        }
        Src::Out(_) => unreachable!("an output written in place is read by no instruction"),
    }
}

/// `dst = op(a, b)` element by element: one tight loop per operation.
fn apply(op: Op, dst: &mut [f64], a: Arg<'_>, b: Arg<'_>) {
    match op {
        Op::Neg => map1(dst, a, |a| -a),
        Op::Bin(BinOp::Add) => map2(dst, a, b, |a, b| a + b),
        Op::Bin(BinOp::Sub) => map2(dst, a, b, |a, b| a - b),
        Op::Bin(BinOp::Mul) => map2(dst, a, b, |a, b| a * b),
        Op::Bin(BinOp::Div) => map2(dst, a, b, |a, b| a / b),
        Op::Bin(BinOp::Pow) => map2(dst, a, b, crate::ast::pow),
        Op::Powi(2) => map1(dst, a, |a| a * a),
        Op::Powi(3) => map1(dst, a, |a| a * a * a),
        Op::Powi(n) => map1(dst, a, |a| a.powi(n)),
        Op::Call(f) => match f {
            Func::Sin => map1(dst, a, f64::sin),
            Func::Cos => map1(dst, a, f64::cos),
            Func::Tan => map1(dst, a, f64::tan),
            Func::Exp => map1(dst, a, f64::exp),
            Func::Ln => map1(dst, a, f64::ln),
            Func::Log1p => map1(dst, a, f64::ln_1p),
            Func::Sqrt => map1(dst, a, f64::sqrt),
            Func::Tanh => map1(dst, a, f64::tanh),
            Func::Abs => map1(dst, a, f64::abs),
            Func::Atan2 => map2(dst, a, b, f64::atan2),
            Func::Hypot => map2(dst, a, b, f64::hypot),
            Func::Min => map2(dst, a, b, f64::min),
            Func::Max => map2(dst, a, b, f64::max),
            f => map2(dst, a, b, |a, b| f.apply(a, b)),
        },
    }
}

#[inline(always)]
fn map1(dst: &mut [f64], a: Arg<'_>, f: impl Fn(f64) -> f64) {
    match a {
        Arg::V(a) => {
            for (d, a) in dst.iter_mut().zip(a) {
                *d = f(*a);
            }
        }
        Arg::S(a) => dst.fill(f(a)),
    }
}

#[inline(always)]
fn map2(dst: &mut [f64], a: Arg<'_>, b: Arg<'_>, f: impl Fn(f64, f64) -> f64) {
    match (a, b) {
        (Arg::V(a), Arg::V(b)) => {
            for ((d, a), b) in dst.iter_mut().zip(a).zip(b) {
                *d = f(*a, *b);
            }
        }
        (Arg::V(a), Arg::S(b)) => {
            for (d, a) in dst.iter_mut().zip(a) {
                *d = f(*a, b);
            }
        }
        (Arg::S(a), Arg::V(b)) => {
            for (d, b) in dst.iter_mut().zip(b) {
                *d = f(a, *b);
            }
        }
        (Arg::S(a), Arg::S(b)) => dst.fill(f(a, b)),
    }
}
