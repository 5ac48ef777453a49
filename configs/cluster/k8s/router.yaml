# cpgrl zenoh router: Deployment + Service (clients connect to tcp/cpgrl-router:7447).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: cpgrl-router
  labels: {app: cpgrl, role: router}
spec:
  replicas: 1
  selector:
    matchLabels: {app: cpgrl, role: router}
  template:
    metadata:
      labels: {app: cpgrl, role: router}
    spec:
      containers:
        - name: router
          image: cpgrl:latest
          command: ["/opt/cpgrl/bin/broker", "--listen", "tcp/0.0.0.0:7447", "--lease-ms", "3000"]
          ports:
            - containerPort: 7447
              name: zenoh
          resources:
            requests: {cpu: "500m", memory: 256Mi}
---
apiVersion: v1
kind: Service
metadata:
  name: cpgrl-router
spec:
  selector: {app: cpgrl, role: router}
  ports:
    - name: zenoh
      port: 7447
      targetPort: 7447
