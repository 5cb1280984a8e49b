
/* sin and cos of one angle with one argument reduction (esiac_sym), for single precision: x - q pi/2 with
 * pi/2 in three parts (Cody and Waite; exact products for |x| <= 8192), then the minimax polynomials of
 * Cephes' sinf and cosf on [-pi/4, pi/4]. Absolute error below 8e-8 (measured against double sin and cos
 * over |x| <= 8192); NaN, Inf and |x| > 8192 go to sinf and cosf. newlib's sinf and cosf reduce the argument
 * each, and gcc fuses them into sincosf only for glibc: this is one reduction per angle everywhere. */
static void @{fn}(float x, float* s, float* c) {
  float j, y, z, sn, cs;
  long q;
  if (!(fabsf(x) <= 8192.0f)) {
    *s = sinf(x);
    *c = cosf(x);
    return;
  }
  j = x * 0.636619772367581343f;
  q = (long)(j >= 0.0f ? j + 0.5f : j - 0.5f);
  j = (float)q;
  y = ((x - j * 1.5703125f) - j * 4.837512969970703125e-4f) - j * 7.54978995489188216e-8f;
  z = y * y;
  sn = ((-1.9515295891e-4f * z + 8.3321608736e-3f) * z - 1.6666654611e-1f) * z * y + y;
  cs = ((2.443315711809948e-5f * z - 1.388731625493765e-3f) * z + 4.166664568298827e-2f) * z * z - 0.5f * z + 1.0f;
  switch (q & 3) {
    case 0: *s = sn; *c = cs; break;
    case 1: *s = cs; *c = -sn; break;
    case 2: *s = -sn; *c = -cs; break;
    default: *s = -cs; *c = sn; break;
  }
}
