// Texture blending (runtime.geometry.model.blend_textures), shared by the head's fragment shader
// (head.frag, per-fragment blending) and the blend pass (blend_quad.frag, per-texel blending
// into the albedo texture, and the read-back tests).
//
// Defines: N_TEXTURES (K), N_TEXTURES_ARRAY (max(K, 1)).
// u_textures holds the package's K images as layers, image row y at texel row y (row 0, the
// top of the image, was uploaded first), with mipmaps. u_texture_weights are
// runtime.geometry.model.texture_weights(...) (already clamped/normalised for 'convex'; as is for
// 'linear'), computed on the CPU each frame.

uniform sampler2DArray u_textures;
uniform float u_texture_weights[N_TEXTURES_ARRAY];

// sum_k w_k T_k at one texel, clipped to [0, 1].
vec4 blended_texel(ivec2 texel) {
    vec4 colour = vec4(0.0);
    for (int k = 0; k < N_TEXTURES; ++k) {
        colour += u_texture_weights[k] * texelFetch(u_textures, ivec3(texel, k), 0);
    }
    return clamp(colour, 0.0, 1.0);
}

// sum_k w_k T_k filtered (mipmapped) at texture coordinate st = (u, 1 - v), clipped to [0, 1].
vec4 blended_sample(vec2 st) {
    vec4 colour = vec4(0.0);
    for (int k = 0; k < N_TEXTURES; ++k) {
        colour += u_texture_weights[k] * texture(u_textures, vec3(st, float(k)));
    }
    return clamp(colour, 0.0, 1.0);
}
