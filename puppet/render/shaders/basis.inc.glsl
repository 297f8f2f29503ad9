uniform sampler2D u_basis;   // RGB32F, texels in rows of u_width
uniform int u_width;
uniform int u_k;
uniform float u_coeffs[64];

vec3 texel(int t) { return texelFetch(u_basis, ivec2(t % u_width, t / u_width), 0).xyz; }
