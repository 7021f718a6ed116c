// GPU articulation, evaluated once per vertex and frame by the transform-feedback pass
// (articulation_feedback.vert) whose output buffer the draw pass reads.
//
// Defines (prepended by runtime/gl/articulation.py): N_PARAMS (P), N_PARAMS_ARRAY (max(P, 1)),
// N_NORMAL_TERMS (T = 1 + P + P(P+1)/2), BASIS_ATTRIBUTES (the declarations
// `in vec3 in_basis_k;`, k < P) and BASIS_SUM (`u_alpha[0] * in_basis_0 + ...`, or vec3(0)).
//
// M and A are vertex attributes (in_mean, in_basis_k): llvmpipe fetches attributes for 8
// vertices at a time, far cheaper than texel fetches. The T normal coefficients do not fit
// in the 16 attributes GL guarantees; they live in u_normal_terms, an RGBA32F texture
// 2^NORMAL_TEXTURE_SHIFT texels wide (define), texel v * T + t holding the coefficient of monomial t of vertex v (order of
// runtime.geometry.normals.normal_coefficients: c0, c_k, then c_kl for k <= l, row-major).

BASIS_ATTRIBUTES
in vec3 in_mean;

uniform float u_alpha[N_PARAMS_ARRAY];
// The monomials of the normal polynomial at alpha, computed on the CPU once per frame:
// [1, alpha_k, alpha_k alpha_l (k <= l)], so the shader is one dot product per vertex.
uniform float u_monomials[N_NORMAL_TERMS];
uniform sampler2D u_normal_terms;

// P(alpha) = M + sum_k alpha_k A_k   (Eq. 4; runtime.geometry.model.articulate)
vec3 articulated_position() {
    return in_mean + BASIS_SUM;
}

// Exact area-weighted vertex normal: n = c0 + sum_k a_k c_k + sum_{k<=l} a_k a_l c_kl,
// normalised; (0, 0, 1) where it vanishes (runtime.geometry.model.vertex_normals).
vec3 articulated_normal(int vertex) {
    int first = vertex * N_NORMAL_TERMS;
    vec3 n = vec3(0.0);
    for (int t = 0; t < N_NORMAL_TERMS; ++t) {
        int i = first + t;
        n += u_monomials[t] * texelFetch(u_normal_terms, ivec2(i & ((1 << NORMAL_TEXTURE_SHIFT) - 1), i >> NORMAL_TEXTURE_SHIFT), 0).xyz;
    }
    float len = length(n);
    return len > 1e-20 ? n / len : vec3(0.0, 0.0, 1.0);
}
