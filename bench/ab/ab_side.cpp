// One side of bench/ab_pair_loop: the pair loop of one revision, compiled from that
// revision's engine/pair_loop.cpp and engine/contact_kernel.hpp (found first on the include
// path) into its own namespaces (RUBBLE_ISA_NS, RUBBLE_KERNEL_NS), so that two revisions'
// loops live in one process. AB_SIDE names the entry point (ab_side_a or ab_side_b).

#include "engine/pair_loop.cpp"

#include "bench/ab/ab_input.hpp"

#include <chrono>
#include <iterator>
#include <type_traits>

extern "C" double AB_SIDE(const rubble::AbInput* in, int calls) {
    rubble::PairLoopArgs a;
    a.x = in->x;
    a.v = in->v;
    a.w = in->w;
    a.r = in->r;
    a.n = in->n;
    a.pi = in->pi;
    a.pj = in->pj;
    a.rp = in->rp;
    a.ca = in->ca;
    a.rr = in->rr;
    a.ir = in->ir;
    static_assert(std::extent_v<decltype(rubble::PairLoopArgs::h)> <= rubble::AbInput::kMaxColumns);
    for (std::size_t c = 0; c < std::size(a.h); ++c) a.h[c] = in->h[c];
    a.np = in->np;
    a.direct = true;
    a.f = in->f;
    a.tau = in->tau;
    a.pack = in->pack;
    const auto t0 = std::chrono::steady_clock::now();
    for (int k = 0; k < calls; ++k)
        (void)rubble::RUBBLE_ISA_NS::pair_loop(a, *in->params, in->dt, in->terms);
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / calls;
}
