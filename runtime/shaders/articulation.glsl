// GPU articulation, evaluated once per vertex and frame by the transform-feedback pass
// (articulation_feedback.vert) whose output buffer the draw pass reads.
//
// Defines (prepended by runtime/renderer.py): N_PARAMS (P), N_PARAMS_ARRAY (max(P, 1)),
// MODEL_STRIDE (texels per vertex = 1 + P + 1 + P + P(P+1)/2).
//
// u_model is an RGB32F texture holding, for vertex v, MODEL_STRIDE consecutive texels
// (row-major, u_model_width texels per row) starting at texel index v * MODEL_STRIDE:
//   [0]                 M_v
//   [1 + k]             A_kv                   (k < P)
//   [1 + P]             c0_v                   normal polynomial, see runtime/normals.py
//   [2 + P + k]         c_kv
//   [2 + 2P + j]        c_klv for the j-th pair k <= l (row-major upper triangle)

uniform sampler2D u_model;
uniform int u_model_width;
uniform float u_alpha[N_PARAMS_ARRAY];

vec3 model_texel(int vertex, int slot) {
    int i = vertex * MODEL_STRIDE + slot;
    return texelFetch(u_model, ivec2(i % u_model_width, i / u_model_width), 0).xyz;
}

// P(alpha) = M + sum_k alpha_k A_k   (Eq. 4; runtime.model.articulate)
vec3 articulated_position(int vertex) {
    vec3 p = model_texel(vertex, 0);
    for (int k = 0; k < N_PARAMS; ++k) {
        p += u_alpha[k] * model_texel(vertex, 1 + k);
    }
    return p;
}

// Exact area-weighted vertex normal: n = c0 + sum_k a_k c_k + sum_{k<=l} a_k a_l c_kl,
// normalised; (0, 0, 1) where it vanishes (runtime.model.vertex_normals).
vec3 articulated_normal(int vertex) {
    int slot = 1 + N_PARAMS;
    vec3 n = model_texel(vertex, slot++);
    for (int k = 0; k < N_PARAMS; ++k) {
        n += u_alpha[k] * model_texel(vertex, slot++);
    }
    for (int k = 0; k < N_PARAMS; ++k) {
        // Horner-like: alpha_k * sum_{l>=k} alpha_l c_kl
        vec3 inner = vec3(0.0);
        for (int l = k; l < N_PARAMS; ++l) {
            inner += u_alpha[l] * model_texel(vertex, slot++);
        }
        n += u_alpha[k] * inner;
    }
    float len = length(n);
    return len > 1e-20 ? n / len : vec3(0.0, 0.0, 1.0);
}
