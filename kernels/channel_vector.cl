// Included by conv3d.cl and deconv3d.cl (not a program of its own): vec_t is TCO output channels as
// one OpenCL vector (float for TCO == 1), with matching loads and stores.
#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#if TCO == 1
typedef float vec_t;
#define VLOAD(i, p) ((p)[i])
#define VSTORE(v, i, p) ((p)[i] = (v))
#else
typedef CAT(float, TCO) vec_t;
#define VLOAD(i, p) CAT(vload, TCO)(i, p)
#define VSTORE(v, i, p) CAT(vstore, TCO)(v, i, p)
#endif
