#!/usr/bin/env python3
"""Makes the patches of bench/floor_pair_loop anew from the working tree's pair loop
(bench/README.md): each variant edits engine/contact_kernel.hpp or engine/pair_loop.cpp,
the edit is written as a patch (git diff), and the file is put back. Run from the
repository's root with the loop committed (the patches are diffs against the index); a
variant whose anchor text the loop no longer has fails in its function (ValueError or
AssertionError in the traceback), to be edited here."""
import re, subprocess
def variant(path, fn, out):
    """Writes fn's edit of path as the patch out; path is left as it was."""
    orig=open(path).read()
    new=fn(orig)
    assert new!=orig
    open(path,'w').write(new)
    d=subprocess.run(['git','diff','--',path],capture_output=True,text=True).stdout
    open(out,'w').write(d)
    open(path,'w').write(orig)

K='engine/contact_kernel.hpp'; P='engine/pair_loop.cpp'
HEAD_MARK="#pragma omp simd\n        for (std::size_t l = 0; l < kT; ++l) {\n"
END_MARK="            B.tjz[b] = tjz;\n        }\n"
def loop_span(s):
    a=s.index(HEAD_MARK)
    b=s.index(END_MARK,a)+len(END_MARK)
    return a,b

def no_law(s):
    a,b=loop_span(s)
    new='''#pragma omp simd
        for (std::size_t l = 0; l < kT; ++l) {
            // bench/floor: no contact law. Every input the law reads is read, every output
            // it writes is written (the closed test is the law's; the values are not forces).
            const std::size_t b = b0 + l;
            const double dx = B.dx[b], dy = B.dy[b], dz = B.dz[b];
            const double dist2 = (dx * dx + dy * dy) + dz * dz;
            const double rs = B.ri[b] + B.rj[b];
            const bool closed = !(dist2 >= rs * rs);
            B.closed[b] = closed ? 1 : 0;
            B.ov[b] = dist2;
            const double q = ((B.vx[b] + B.vy[b]) + (B.vz[b] + B.wix[b])) +
                             ((B.wiy[b] + B.wiz[b]) + (B.wjx[b] + B.wjy[b])) +
                             ((B.wjz[b] + CA[l] * B.sig[b]) + (RR[l] + IR[l]));
            Hsx[l] = blend(closed, q, Hsx[l]);
            Hsy[l] = blend(closed, dx, Hsy[l]);
            Hsz[l] = blend(closed, dy, Hsz[l]);
            HMx[l] = blend(closed, dz, HMx[l]);
            HMy[l] = blend(closed, q, HMy[l]);
            HMz[l] = blend(closed, dx, HMz[l]);
            Hnx[l] = blend(closed, dy, Hnx[l]);
            Hny[l] = blend(closed, dz, Hny[l]);
            Hnz[l] = blend(closed, q, Hnz[l]);
            Hage[l] = blend(closed, dt, Hage[l]);
            B.Fx[b] = dx;
            B.Fy[b] = dy;
            B.Fz[b] = dz;
            B.tix[b] = q;
            B.tiy[b] = dx;
            B.tiz[b] = dy;
            B.tjx[b] = dz;
            B.tjy[b] = q;
            B.tjz[b] = dx;
        }
'''
    return s[:a]+new+s[b:]

def no_adding(s):
    old="""            for (std::size_t c = 0; c < nb; ++c) {
                const std::size_t b = idx[c], k = k0 + b;"""
    new="""            // bench/floor: no direct adding (the forces are not summed; the count is)
            for (std::size_t c = 0; c < (kDirect ? 0 : nb); ++c) {
                const std::size_t b = idx[c], k = k0 + b;"""
    assert old in s; return s.replace(old,new)

def hist_l1(s):
    old="""            evaluate_pairs<kCoh, kFric, kRoll>(src, k0, len, B, p, dt);"""
    new="""            // bench/floor: the history of every block in one block of tiles that stays in
            // the L1 cache (its values are other pairs': the law is branch-free)
            PairSource s1 = src;
            for (int c = 0; c < 10; ++c)
                s1.h[c] = scratch + c * kHistoryTile - (k0 / kHistoryTile) * 10 * kHistoryTile;
            evaluate_pairs<kCoh, kFric, kRoll>(s1, k0, len, B, p, dt);"""
    assert old in s; s=s.replace(old,new)
    old="""        std::uint32_t idx[kB], open[kB]; // closed and open pairs of a block"""
    assert old in s
    return s.replace(old, old+"""
        alignas(64) static thread_local double scratch[10 * kB] = {};""")

variant(K,no_law,'bench/floor/no_law.patch')
variant(P,no_adding,'bench/floor/no_adding.patch')
variant(P,hist_l1,'bench/floor/history_in_l1.patch')
