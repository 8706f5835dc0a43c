"""Eight outputs of one direct sum in one pass over its taps (`bowsim_core.model.fftconv` heads).

`head_pass(head, hs, hist, xs, n)` returns the tuple (y_0 .. y_7),

    y_i = sum_{j < n} head[hs + j] hist[xs + j + i],

the far head sums of eight consecutive steps (the window slides by one sample per step). Each
tap costs one broadcast and one load of eight history samples for eight fused multiply-adds,
where eight separate sums load the tap and the history once per output: the loop is bound by
loads (docs/modules.md, issue 17).

It is an LLVM intrinsic because numba leaves LLVM's SLP vectoriser off, so eight scalar
accumulators in plain code stay scalar. The vector is ``<8 x double>``; LLVM splits it on
cores without 512-bit registers, with the same lane operations. The taps go round-robin into
`UNROLL` accumulators, which are summed in a fixed order, then the remaining taps in order, so
the result does not depend on the machine.
"""

from __future__ import annotations

from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

LANES = 8  # outputs per pass (steps per head block)
UNROLL = 4  # independent accumulators (FMA latency)


@intrinsic
def head_pass(typingctx, head, hs, hist, xs, n):
    """(y_0 .. y_7), y_i = sum_{j < n} head[hs + j] hist[xs + j + i] (uintp indices)."""
    sig = types.UniTuple(types.float64, LANES)(head, hs, hist, xs, n)

    def codegen(context, builder, signature, args):
        head_v, hs_v, hist_v, xs_v, n_v = args
        hp = context.make_array(signature.args[0])(context, builder, head_v).data
        xp = context.make_array(signature.args[2])(context, builder, hist_v).data
        i64, i32 = ir.IntType(64), ir.IntType(32)
        vec = ir.VectorType(ir.DoubleType(), LANES)
        zero = ir.Constant(vec, [0.0] * LANES)
        fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vec, [vec] * 3),
                                             f"llvm.fma.v{LANES}f64")

        def const(v):
            return ir.Constant(i64, v)

        def tap(j, acc):  # acc + head[hs + j] * hist[xs + j : xs + j + LANES]
            h = builder.load(builder.gep(hp, [builder.add(hs_v, j)]))
            hv = builder.shuffle_vector(
                builder.insert_element(ir.Constant(vec, ir.Undefined), h, ir.Constant(i32, 0)),
                ir.Constant(vec, ir.Undefined), ir.Constant(ir.VectorType(i32, LANES),
                                                            [0] * LANES))
            x = builder.gep(xp, [builder.add(xs_v, j)])
            xv = builder.load(builder.bitcast(x, vec.as_pointer()), align=8)
            return builder.call(fma, [hv, xv, acc])

        def loop(name, more, init, body):
            """Emit a counted loop over phis (j, accumulators...); return their exit values."""
            pre = builder.basic_block
            lp = builder.append_basic_block(name + ".loop")
            end = builder.append_basic_block(name + ".end")
            builder.cbranch(more(init[0]), lp, end)
            builder.position_at_end(lp)
            phis = [builder.phi(v.type) for v in init]
            nxt = body(*phis)
            last = builder.basic_block
            for p, v0, v1 in zip(phis, init, nxt, strict=True):
                p.add_incoming(v0, pre)
                p.add_incoming(v1, last)
            builder.cbranch(more(nxt[0]), lp, end)
            builder.position_at_end(end)
            outs = []
            for v0, v1 in zip(init, nxt, strict=True):
                p = builder.phi(v0.type)
                p.add_incoming(v0, pre)
                p.add_incoming(v1, last)
                outs.append(p)
            return outs

        def main_body(j, *accs):
            return [builder.add(j, const(UNROLL))] + [
                tap(builder.add(j, const(u)), a) for u, a in enumerate(accs)]

        j, *accs = loop(
            "head_pass.main",
            lambda jj: builder.icmp_unsigned("<=", builder.add(jj, const(UNROLL)), n_v),
            [const(0)] + [zero] * UNROLL, main_body)
        acc = accs[0]
        for a in accs[1:]:
            acc = builder.fadd(acc, a)
        _, acc = loop("head_pass.tail", lambda jj: builder.icmp_unsigned("<", jj, n_v),
                      [j, acc], lambda jj, a: [builder.add(jj, const(1)), tap(jj, a)])
        lanes = [builder.extract_element(acc, ir.Constant(i32, k)) for k in range(LANES)]
        return context.make_tuple(builder, signature.return_type, lanes)

    return sig, codegen


@intrinsic
def near_sum(typingctx, head, hs, hist, xs):
    """sum_{k < 8} head[hs + k] hist[xs + k] (uintp indices).

    One vector multiply, then the lanes summed pairwise in a fixed order (k and k+4, then k
    and k+2, then 0 and 1).
    """
    sig = types.float64(head, hs, hist, xs)

    def codegen(context, builder, signature, args):
        head_v, hs_v, hist_v, xs_v = args
        hp = context.make_array(signature.args[0])(context, builder, head_v).data
        xp = context.make_array(signature.args[2])(context, builder, hist_v).data
        i32 = ir.IntType(32)
        vec = ir.VectorType(ir.DoubleType(), LANES)

        def load(ptr, i):
            return builder.load(builder.bitcast(builder.gep(ptr, [i]), vec.as_pointer()), align=8)

        v = builder.fmul(load(hp, hs_v), load(xp, xs_v))
        width = LANES
        while width > 1:
            width //= 2
            mask = ir.VectorType(i32, width)
            lo = builder.shuffle_vector(v, v, ir.Constant(mask, list(range(width))))
            hi = builder.shuffle_vector(v, v, ir.Constant(mask, list(range(width, 2 * width))))
            v = builder.fadd(lo, hi)
        return builder.extract_element(v, ir.Constant(i32, 0))

    return sig, codegen
