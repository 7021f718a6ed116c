#include "articulation.glsl"

// Articulation pass, run once per frame as transform feedback (one point per package vertex):
// its output buffer is the vertex buffer the draw pass (head.vert) reads, and what
// Renderer.articulate reads back.
out vec3 out_position;
out vec3 out_normal;

void main() {
    out_position = articulated_position();
    out_normal = articulated_normal(gl_VertexID);
}
