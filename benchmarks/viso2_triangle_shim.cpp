// libviso2's triangle.cpp is J. R. Shewchuk's Triangle 1.6 in single precision behind two C++ entry
// points. When that file is not at hand, benchmarks/build_viso2.sh compiles Shewchuk's own triangle.c
// (1.6) as C with -DSINGLE -DREAL=float, its two functions renamed shewchuk_*, and links this shim,
// which gives libviso2's matcher the C++ symbols it calls. The structures have the same layout
// (libviso2's triangle.h: Triangle's triangulateio with REAL = float), so a declaration suffices here.
struct triangulateio;

extern "C" void shewchuk_triangulate(char *, triangulateio *, triangulateio *, triangulateio *);
extern "C" void shewchuk_trifree(void *);

void triangulate(char *switches, triangulateio *in, triangulateio *out, triangulateio *vorout) {
  shewchuk_triangulate(switches, in, out, vorout);
}

void trifree(int *memptr) { shewchuk_trifree(memptr); }
